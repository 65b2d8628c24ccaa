"""The positioning service: scenario keys, camera layout, fix noise, timing, switching."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from fleet import scenario as sc
from fleet.analysis.estimation import estimation_summary
from fleet.analysis.record import Record
from fleet.wire import messages as m
from fleet.wire.messages import PoseFix
from positioning.cameras import fov_rad, layout
from positioning.messages import CameraCommand, CameraStatus, PositioningStats
from positioning.service import PositioningNode
from positioning.spec import CameraEventSpec, CameraModelSpec, CameraSpec, PositioningSpec, validate_positioning

CAMS = {"mode": "cameras"}  # the default 2 x 2 grid over [-2.5, 2.5]^2


def scenario(robots: int = 3, **positioning) -> sc.Scenario:
    """The testbed with these ``PositioningSpec`` fields (the loader's own path is tested below;
    ``Scenario.replace`` re-checks the L1 design, 0.7 s a call)."""
    pos = PositioningSpec(**positioning)
    validate_positioning(pos, sc.ScenarioError)
    base = sc.load("testbed")
    return dataclasses.replace(base, run=dataclasses.replace(base.run, robots=robots)).with_section("positioning", pos)


def run_static(
    s: sc.Scenario, poses: list[tuple[float, float, float]], ticks: int, inject: dict[int, list] | None = None, seed: int = 0
) -> list:
    """Feed the service still robots for ``ticks`` ticks; return everything it sent."""
    node = PositioningNode(s, seed)
    out: list = []
    inbox: list = []
    for k in range(ticks):
        out.extend(node.tick(k, m_canonical(inbox + (inject or {}).get(k, []))))
        t1 = (k + 1) * s.run.tick_s
        inbox = [m.Truth(i, k + 1, t1, x, y, th, 0.0, 0.0) for i, (x, y, th) in enumerate(poses)]
    out.extend(node.finish())
    return out


def m_canonical(inbox: list) -> list:
    from fleet.nodes import canonical

    return canonical(inbox)


def poses_of(out: list) -> dict[int, list[tuple]]:
    """robot id -> [(arrival t_s, pose record), ...]"""
    got: dict[int, list[tuple]] = {}
    for msg in out:
        if isinstance(msg, PoseFix):
            p = (msg.robot_id, msg.capture_t_s, msg.x, msg.y, msg.theta, msg.sigma_pos_m, msg.sigma_theta_rad, msg.cameras)
            got.setdefault(msg.robot_id, []).append((msg.t_s, p))
    return got


# ----------------------------------------------------------------------------- scenario keys


def test_defaults_are_one_ideal_global_camera():
    s = sc.Scenario()
    (cam,) = layout(s.positioning)
    assert cam.is_global and cam.sees(1e6, -1e6) and cam.sigma_pos_m == 0.0


def test_scenario_keys_load_and_bad_ones_are_refused():
    s = sc.load("testbed").replace(
        positioning=dict(
            mode="cameras",
            events=[{"t_s": 1.0, "camera": 2, "on": False}],
            outages_s=[[2.0, 3.0]],
            camera={"fps": 15.0},
            filter={"kind": "kalman"},
            odometry={"turn_bias_rps": 0.01},
        )
    )
    assert s.positioning.events[0].camera == 2 and s.positioning.camera.fps == 15.0
    bad = [
        ({"mode": "gps"}, "positioning.mode"),
        ({"camera": {"fov": 1.0}}, "unknown key 'fov'"),
        ({"mode": "cameras", "events": [{"t_s": 1.0, "camera": 4}]}, "camera 4 does not exist"),
        ({"camera": {"detection_prob": 0.0}}, "detection_prob"),
        ({"outages_s": [[3.0, 2.0]]}, "outages_s"),
        ({"filter": {"kind": "ukf"}}, "filter.kind"),
        ({"filter": {"history_s": 0.05}}, "history_s"),
    ]
    for over, text in bad:
        with pytest.raises(sc.ScenarioError, match=text) as exc:
            sc.load("testbed").replace(positioning=over)
        assert "\n" not in str(exc.value)


# ----------------------------------------------------------------------------- layout


def _coverage(cams, xs, ys):
    return np.array([[sum(c.sees(x, y) for c in cams) for x in xs] for y in ys])


def test_default_grid_covers_the_arena_with_overlapping_seams():
    p = scenario(**CAMS).positioning
    cams = layout(p)
    assert len(cams) == 4 and [(c.x_m, c.y_m) for c in cams] == [(-1.25, -1.25), (1.25, -1.25), (-1.25, 1.25), (1.25, 1.25)]
    g = np.linspace(-2.5, 2.5, 101)
    cov = _coverage(cams, g, g)
    assert cov.min() >= 1  # every spot of the floor is seen
    xs = np.array([-0.14, 0.0, 0.14])  # inside the 0.3 m seam between cameras 0 and 1
    assert _coverage(cams, xs, [-1.0])[0].tolist() == [2, 2, 2]
    assert _coverage(cams, [0.2, -0.2], [-1.0])[0].tolist() == [1, 1]
    # the layout follows the arena given in the scenario
    p2 = scenario(**CAMS, arena_x_m=(0.0, 8.0), arena_y_m=(0.0, 4.0), grid=(4, 2)).positioning
    cams2 = layout(p2)
    assert len(cams2) == 8 and cams2[0].x_m == 1.0 and cams2[7].y_m == 3.0
    assert _coverage(cams2, np.linspace(0, 8, 81), np.linspace(0, 4, 41)).min() >= 1
    assert all(c.half_w_m == pytest.approx(1.15) for c in cams2)


def test_explicit_camera_layout():
    s = scenario(
        mode="cameras", cameras=(CameraSpec(-1.0, 0.0, 0.0, 0.8, 0.6, 0.01), CameraSpec(1.5, 0.0, math.pi / 2, 0.8, 0.6))
    )
    a, b = layout(s.positioning)
    assert fov_rad(a) == pytest.approx((0.8, 0.6)) and a.capture_time(3) == pytest.approx(0.01 + 3 / 30)
    assert a.half_w_m == pytest.approx(3.0 * math.tan(0.4) - 0.075)
    # camera b is turned a quarter: its long (x) image axis lies along the floor's y axis
    assert b.sees(1.5, 1.1) and not b.sees(2.6, 0.0) and b.sees(2.2, 0.0)
    with pytest.raises(sc.ScenarioError, match="camera 2 does not exist"):
        validate_positioning(dataclasses.replace(s.positioning, events=(CameraEventSpec(1.0, 2, False),)), sc.ScenarioError)


def test_noise_grows_toward_the_image_edge():
    cam = layout(scenario(**CAMS).positioning)[0]
    centre = cam.sigma(cam.x_m, cam.y_m)
    edge = cam.sigma(cam.x_m + cam.half_w_m, cam.y_m + cam.half_h_m)
    assert edge[0] > 1.5 * centre[0] and edge[1] > 1.5 * centre[1]


# ----------------------------------------------------------------------------- noise statistics


def test_fix_noise_matches_the_configured_camera_noise():
    """Still robots at three spots of camera 0's image; errors vs the configured statistics."""
    s = scenario(robots=30, **CAMS, camera=CameraModelSpec(calibration_m=0.0, calibration_rad=0.0))  # noise only
    c = s.positioning.camera
    spots = {"centre": (-1.25, -1.25), "corner": (-2.6, -2.6), "seam": (0.0, -1.25)}
    poses = [(x, y, 0.37 * i - 3.0) for i, (x, y) in enumerate(v for v in spots.values() for _ in range(10))]
    out = run_static(s, poses, ticks=220)
    got = poses_of(out)
    # configured: a marker point is located to pixel_noise_px pixels of 2 * 1.475 m / 480 px
    m_per_px = 2 * (1.25 + s.positioning.overlap_m / 2 + c.marker_size_m / 2) / c.resolution_px[1]
    s_pt = c.pixel_noise_px * m_per_px
    base_p, base_t = s_pt / math.sqrt(2), math.sqrt(2) * s_pt / c.marker_size_m
    half = 1.25 + 0.15 + 0.075

    def edge(dx, dy):
        return 1 + c.edge_noise_gain * 0.5 * ((dx / half) ** 2 + (dy / half) ** 2)

    expect = {
        "centre": (base_p, base_t),
        "corner": (base_p * edge(1.35, 1.35), base_t * edge(1.35, 1.35)),
        "seam": (base_p * edge(1.25, 0) / math.sqrt(2), base_t * edge(1.25, 0) / math.sqrt(2)),
    }
    for j, name in enumerate(spots):
        ex, ey, et, rep_p, masks = [], [], [], [], set()
        for i in range(10 * j, 10 * j + 10):
            x, y, th = poses[i]
            for _, p in got[i]:
                masks.add(p[7])
                if name == "seam" and p[7] != 0b11:
                    continue  # one of the two cameras missed it: not fused
                ex.append(p[2] - x)
                ey.append(p[3] - y)
                et.append(math.remainder(p[4] - th, 2 * math.pi))
                rep_p.append(p[5])
        n = len(ex)
        assert n > 10 * 200 * (0.9 if name != "seam" else 0.85)  # ~20 fixes per robot and second
        sp, st = expect[name]
        e = np.array([ex, ey]).ravel()
        assert abs(np.std(e) / sp - 1) < 0.05, (name, np.std(e), sp)
        assert abs(np.std(et) / st - 1) < 0.06, (name, np.std(et), st)
        assert abs(np.mean(e)) < 4 * sp / math.sqrt(2 * n) and abs(np.mean(et)) < 4 * st / math.sqrt(n)
        assert np.allclose(rep_p, sp)  # what the fusion center reports is what it draws
        assert masks == ({0b1, 0b10, 0b11} if name == "seam" else {0b1})


def test_global_mode_noise_and_latency():
    s = scenario(robots=20, pos_noise_m=0.01, heading_noise_rad=0.02, latency_s=0.1)
    poses = [(0.2 * i, -0.1 * i, 0.1 * i) for i in range(20)]
    got = poses_of(run_static(s, poses, ticks=200))
    e = np.array([[p[2] - poses[i][0], p[3] - poses[i][1]] for i in got for _, p in got[i]])
    et = np.array([math.remainder(p[4] - poses[i][2], 2 * math.pi) for i in got for _, p in got[i]])
    assert len(e) == 20 * 198  # every frame of every robot (no dropouts in global mode)
    assert abs(np.std(e) / 0.01 - 1) < 0.04 and abs(np.std(et) / 0.02 - 1) < 0.05
    delays = {round(t - p[1], 9) for i in got for t, p in got[i]}
    assert delays == {0.1}


def test_camera_fixes_are_stamped_with_capture_time_and_arrive_after_the_latency():
    s = scenario(**CAMS)
    cam = layout(s.positioning)[0]
    got = poses_of(run_static(s, [(-1.0, -1.0, 0.0)], ticks=60))
    delays = np.array([t - p[1] for t, p in got[0]])
    caps = np.array([p[1] for _, p in got[0]])
    assert np.all(delays >= cam.latency_s - 1e-9) and np.all(delays < cam.latency_s + 2 * s.run.tick_s)
    assert np.allclose(caps / cam.period_s, np.round(caps / cam.period_s))  # frame times n / fps
    assert np.all(np.diff(caps) > 0)


# ----------------------------------------------------------------------------- faults


def test_scheduled_camera_switch_and_service_outage():
    s = scenario(**CAMS, events=(CameraEventSpec(1.0, 0, False), CameraEventSpec(2.0, 0, True)), outages_s=((3.0, 3.5),))
    poses = [(-1.25, -1.25, 0.0), (0.0, -1.25, 0.0), (1.25, 1.25, 0.0)]  # cam 0 only, seam 0/1, cam 3
    out = run_static(s, poses, ticks=100)
    got = poses_of(out)
    cap0 = np.array([p[1] for _, p in got[0]])
    assert not np.any((cap0 >= 1.0) & (cap0 < 2.0)) and np.any(cap0 >= 2.0) and np.any(cap0 < 1.0)
    seam_masks = {p[7] for _, p in got[1] if 1.0 <= p[1] < 2.0}
    assert seam_masks == {0b10}  # camera 1 alone while camera 0 is off
    for i in range(3):  # the whole service stopped: nothing captured, nothing sent
        assert not any(3.0 <= p[1] < 3.5 for _, p in got[i])
    assert not any(isinstance(x, PoseFix) and 3.0 <= x.t_s < 3.5 for x in out)
    status = [(round(x.t_s, 6), x.on_mask, x.service_on) for x in out if isinstance(x, CameraStatus)]
    # sent with the tick after the change (what a node returns from tick k carries t_{k+1})
    assert status == [
        (0.05, 0b1111, True),
        (1.05, 0b1110, True),
        (2.05, 0b1111, True),
        (3.05, 0b1111, False),
        (3.55, 0b1111, True),
    ]


def test_live_camera_command():
    s = scenario(**CAMS)
    poses = [(-1.25, -1.25, 0.0), (1.25, 1.25, 0.0)]
    out = run_static(s, poses, ticks=60, inject={20: [CameraCommand(-1, False)], 30: [CameraCommand(3, True)]})
    got = poses_of(out)
    t0 = [p[1] for _, p in got[0]]
    t3 = [p[1] for _, p in got[1]]
    # a command delivered at tick k acts on the frames of that tick, captured in (t_{k-1}, t_k]
    assert max(t0) <= 0.95 + 1e-9  # every camera off from tick 20 on
    assert not any(0.95 < t <= 1.45 + 1e-9 for t in t3) and max(t3) > 2.0  # camera 3 back at tick 30


def test_mixups_are_counted_and_resolved_at_the_seams():
    s = scenario(robots=6, **CAMS, camera=CameraModelSpec(mixup_prob=0.2))
    poses = [(-1.0, -1.0, 0.0), (-1.5, -1.0, 0.0), (-1.0, -1.5, 0.0), (0.0, 1.0, 0.0), (0.05, 1.3, 0.0), (0.0, 1.6, 0.0)]
    out = run_static(s, poses, ticks=100)
    (st,) = [x for x in out if isinstance(x, PositioningStats)]
    assert st.mixups > 50 and st.conflicts > 10
    got = poses_of(out)
    wrong = sum(math.hypot(p[2] - poses[i][0], p[3] - poses[i][1]) > 0.1 for i in got for _, p in got[i])
    assert 0 < wrong < 0.3 * sum(len(v) for v in got.values())


def test_the_service_is_a_pure_function_of_its_inbox():
    s = scenario(robots=5, **CAMS, camera=CameraModelSpec(mixup_prob=0.05))
    poses = [(-2.0 + i, -0.1 * i, 0.3 * i) for i in range(5)]
    a = [m.encode(x) for x in run_static(s, poses, ticks=80, seed=3)]
    b = [m.encode(x) for x in run_static(s, poses, ticks=80, seed=3)]
    c = [m.encode(x) for x in run_static(s, poses, ticks=80, seed=4)]
    assert a == b and a != c
    msg = next(x for x in run_static(s, poses, ticks=5) if isinstance(x, PoseFix))
    assert m.decode(m.encode(msg)) == msg and m.check_sender(m.topic_of(msg), msg)


# ----------------------------------------------------------------------------- summary


def test_estimation_summary():
    s = scenario(robots=2)
    s = dataclasses.replace(s, run=dataclasses.replace(s.run, duration_s=0.2))
    rec = Record.empty(s, [(0.0, 0.0, 0.0), (1.0, 0.0, 0.0)], m.TargetState(0, 0.0, 0, 0, 0, 0, 0))
    rec.truth[:, :, :3] = 0.0
    rec.est[:] = 0.0
    rec.est[2, 0] = (0.03, 0.04, 0.1)
    age = np.full((s.ticks + 1, 2), 0.1)
    age[3, 1] = 0.5
    out = estimation_summary(rec, age)
    assert out["est_pos_error_max_m"] == pytest.approx(0.05)
    assert out["est_heading_error_max_rad"] == pytest.approx(0.1)
    assert out["fix_age_max_s"] == pytest.approx(0.5) and out["dead_reckoning_fraction"] == pytest.approx(1 / 8)
    assert np.isnan(estimation_summary(rec)["fix_age_mean_s"])  # the record holds no ages


# ----------------------------------------------------------------------------- command line


def test_camera_command_line_refuses_bad_input(tmp_path, capsys):
    from fleet import cli

    assert cli.main(["camera", "x", "off"]) == 2
    assert cli.main(["camera", "1", "dim"]) == 2
    assert cli.main(["camera", "1", "off", "--run-dir", str(tmp_path)]) == 2  # no fleet running there
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 3 and all(line.startswith("error: ") for line in err), err
