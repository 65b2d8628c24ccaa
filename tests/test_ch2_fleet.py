"""Chapter 2 as a fleet: the UAVs as a node kind on the same runtime.

The claims of Section 2.6 (in-process, lockstep, fixed seeds; the single-UAV runs at a
coarser 0.2 s tick and 5 Hz camera, which the exact arcs and the exactly discretised
estimator allow, to keep the tests short), the Zenoh run equal to the in-process one, the
design checks at load, the target's weaving path and the seams the kind plugs into. The
five-seed tables are `fleet study chapter2` (README).
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from functools import cache
from pathlib import Path

import numpy as np
import pytest

from fleet import scenario as sc
from fleet.analysis import metrics
from fleet.analysis import uavs as ua
from fleet.analysis.record import Record, recorded_patterns
from fleet.control import uav_guidance as G
from fleet.lab import studies
from fleet.nodes import uav
from fleet.runtime import inproc
from fleet.wire import keys
from fleet.wire.uavs import UAVTelemetry
from target.node import TargetNode
from target.path import rates_at, state_at

ROOT = Path(__file__).resolve().parents[1]
LAUNCH = [sys.executable, str(ROOT / "launch.py")]
COARSE = (("run", (("tick_s", 0.2),)), ("uavs", (("frame_period_s", 0.2),)))
SINGLE_S = 1000.0  # the range settles within 2 % after 750-900 s (the study, 0.1 s tick)
COOP_S = 150.0  # the phases settle within 2 deg after ~75 s


def _over(pairs: tuple) -> dict:
    return {k: dict(v) if isinstance(v, tuple) else v for k, v in pairs}


@cache
def _run(name: str, duration_s: float, seed: int = 0, over: tuple = ()) -> tuple[Record, dict]:
    o = {k: _over(v) for k, v in over}
    o = sc.merge(o, {"run": {"duration_s": duration_s}})
    rec, _ = inproc.run(sc.load(name).replace(**o), seed)
    return rec, metrics.compute(rec)


def _coarse(name: str, seed: int = 0) -> tuple[Record, dict]:
    return _run(name, SINGLE_S, seed, COARSE)


# ----------------------------------------------------------------------------- the seams


def test_the_runtime_and_the_transports_never_name_the_uavs():
    """The kind registers itself: no module of the runtime, the clock or the transports knows it."""
    for path in sorted((ROOT / "fleet" / "runtime").glob("*.py")):
        assert "uav" not in path.read_text().lower(), path.name


def test_the_collector_records_the_uavs_topics_and_refuses_impostors():
    assert keys.UAV_TELEMETRIES in recorded_patterns()
    rec, _ = _run("ch2-cooperative-3", 0.5)
    fields = [0.1, 5.0, 0.0, 10.0, 0.0, 0.0, 0.0, 0.2, 1.0, 2.0, 3.0, 4.0, 0.5, 0.0]
    good = UAVTelemetry(2, 3, 0.3, *fields, 1, 0.1, 0)
    bad_id = UAVTelemetry(3, 3, 0.3, *fields, 1, 0.1, 0)  # the fleet has UAVs 0..2
    bad_tick = UAVTelemetry(0, 10**6, 0.3, *fields, 1, 0.1, 0)
    assert rec.observe([good, bad_id, bad_tick]) == 2
    assert rec.extra["uav_estimate"][3, 2].tolist() == [0.2, 3.0, 4.0, 1.0, 2.0, 0.5]


def test_the_viewer_layout_has_the_uavs_plots():
    from fleet.recording import uavs as views  # registers the UAVs' views and tabs
    from fleet.recording.style import _KIND_TABS

    tabs = dict(_KIND_TABS)["UAVs"]
    coop = [ents[0] for _, ents in tabs(sc.load("ch2-cooperative-3"))]
    assert coop[0] == "fleet/phase_difference_deg" and "per_uav/range_m" in coop
    assert "fleet/phase_difference_deg" not in [e[0] for _, e in tabs(sc.load("ch2-static"))]
    assert tabs(sc.load("ch4-flock-30")) == [] and views.KIND == uav.KIND


def test_uavs_start_at_the_stated_range_with_their_heading():
    s = sc.load("ch2-cooperative-3")
    poses = np.array(uav.start_poses(s, 4))
    rho = np.hypot(*(poses[:, :2] - s.target.start_xy_m).T)
    assert np.all((rho >= 5.0) & (rho <= 36.0))
    node = uav.UAVNode(s, 1, 4)
    assert node.state.x_m == poses[1, 0] and math.cos(node.state.psi_rad) == pytest.approx(math.sin(poses[1, 2]))


def test_the_weaving_path_is_the_integral_of_its_speed_and_heading():
    """Fig 2.6's target: d/dt of the position is V(t) [cos, sin](heading(t)), across the
    quadrature's whole-second segments too; the rates are those of the closed forms; the
    other path kinds keep w = 0."""
    s = sc.load("ch2-time-varying")
    tg = s.target
    for t in (0.3, 1.0, 57.999, 58.0, 612.5):
        h = 1e-4
        (x0, y0, _, _), (x1, y1, _, _) = state_at(tg, t - h), state_at(tg, t + h)
        _, _, th, v = state_at(tg, t)
        assert ((x1 - x0) / (2 * h), (y1 - y0) / (2 * h)) == pytest.approx((v * math.cos(th), v * math.sin(th)), abs=1e-5)
        dv, dth = rates_at(tg, t)
        assert (state_at(tg, t + h)[3] - state_at(tg, t - h)[3]) / (2 * h) == pytest.approx(dv, abs=1e-6)
        assert (state_at(tg, t + h)[2] - state_at(tg, t - h)[2]) / (2 * h) == pytest.approx(dth, abs=1e-6)
    assert 8.0 <= min(state_at(tg, t)[3] for t in range(0, 200)) and max(state_at(tg, t)[3] for t in range(0, 200)) <= 12.0
    turning = sc.load("ch4-turn-20")  # a heading schedule
    assert rates_at(turning.target, 5.0) == (0.0, 0.0) and TargetNode(turning).tick(3, [])[0].w == 0.0


# ----------------------------------------------------------------------------- checks at load


def test_a_bad_uav_design_is_refused_at_load_in_one_line(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text('extends = "ch2-cooperative-3"\n[uavs]\ndesired_ranges_m = [10.0, 10.0, 10.0]\n')
    r = subprocess.run([*LAUNCH, str(path), "--transport", "inproc", "--no-record"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r.stderr
    assert "Assumption 1" in r.stderr and len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr


@pytest.mark.parametrize(
    "name,over,words",
    [
        ("ch2-cooperative-3", {"target": {"speed_mps": 3.0}}, "static target"),  # Section 2.5
        ("ch2-cooperative-3", {"uavs": {"phases_deg": [0.0, 45.0]}}, "phases_deg"),
        ("ch2-constant-velocity", {"uavs": {"estimator": {"velocity_bound_mps": 35.0}}}, "(2.24)"),  # m > 0 needs V_t < V_g
        ("ch2-constant-velocity", {"uavs": {"estimator": {"velocity_bound_mps": 8.0}}}, "Theorem 1"),  # |omega| > mu_b
        ("ch2-static", {"uavs": {"law": "loiter"}}, "uavs.law"),
        ("ch2-static", {"uavs": {"camera_latency_s": 0.25}}, "whole number of ticks"),
        ("ch2-time-varying", {"target": {"speed_wave_mps": 12.0}}, "never stops"),
        ("ch2-static", {"uavs": {"estimator": {"a_m_per_s": 2.0}}}, "Hurwitz"),
    ],
)
def test_the_design_checks_of_the_uavs(name, over, words):
    with pytest.raises(sc.ScenarioError) as err:
        sc.load(name).replace(**over)
    assert words in str(err.value) and "\n" not in str(err.value)


# ----------------------------------------------------------------------------- Section 2.6's claims


def test_a_static_target_is_orbited_at_rho_d_with_2_16_and_the_estimate_obeys_theorem_1():
    """Fig 2.3 with the camera, (2.4) and the estimator in the loop: rho -> rho_d, eta -> 0, the
    Lyapunov function (2.18) of the recorded trajectory ends near 0, and every frame's
    estimation error is inside Theorem 1's bound."""
    rec, out = _coarse("ch2-static")
    rho_d = sc.load("ch2-static").uavs.desired_ranges_m[0]
    assert out["uav_range_error_final_max_m"] < 0.01 * rho_d
    assert out["uav_range_settled_s"] < 0.9 * SINGLE_S and out["uav_eta_r_final_max_deg"] < 1.0
    g = ua.geometry(rec)
    v = np.array([G.lyapunov(e, r, rho_d) for e, r in zip(g["eta_r"][:, 0], g["rho"][:, 0])])
    assert v[-1] < 1e-3 * v[0]
    assert out["uav_theorem1_violations"] == 0 and out["uav_estimator_frames"] == SINGLE_S / 0.2 and out["uav_frames_lost"] == 0
    assert out["uav_velocity_error_final_mps"] < 0.1 * out["uav_theorem1_precision_mps"]


def test_a_moving_target_needs_2_25_the_static_law_fails_on_it():
    """Figs 2.4-2.5: on the 10 m/s target (2.25) fed by the estimator brings rho to rho_d, while
    (2.16) leaves it swinging by about a third of rho_d; the estimator is inside Theorem 1 in both."""
    _, right = _coarse("ch2-constant-velocity")
    _, wrong = _coarse("ch2-constant-velocity-2-16")
    rho_d = 300.0
    assert right["uav_range_error_final_m"] < 0.02 * rho_d and right["uav_range_settled_s"] < SINGLE_S
    assert wrong["uav_range_error_final_max_m"] > 0.3 * rho_d and wrong["uav_range_settled_s"] == math.inf
    assert right["uav_theorem1_violations"] == wrong["uav_theorem1_violations"] == 0
    assert right["uav_velocity_error_final_mps"] < 1.0  # of 10 m/s, once the orbit is reached


def test_2_29_tracks_the_weaving_target_with_the_speed_as_second_input():
    """Fig 2.6: (2.29) with the target's true motion: rho -> rho_d while V_t weaves over 8-12 m/s,
    and (2.29b) keeps V_g / V_t at its start value (3)."""
    rec, out = _coarse("ch2-time-varying")
    assert out["uav_range_error_final_max_m"] < 0.01 * 300.0
    ratio = rec.truth[1:, 0, 3] / rec.target[1:, 3]
    assert np.ptp(rec.target[1:, 3]) > 3.5 and np.ptp(ratio) < 0.01 * ratio[0] and ratio[0] == pytest.approx(3.0, rel=1e-2)


def test_three_uavs_reach_their_phase_differences_over_the_radio():
    """Fig 2.8: 45 and 90 deg over the string topology, every radius reached; with the radio cut
    the phases drift apart (the coupling travels on the radio)."""
    _, out = _run("ch2-cooperative-3", COOP_S)
    assert out["uav_phase_error_final_max_deg"] < 1.0 and out["uav_phase_settled_s"] < 0.7 * COOP_S
    assert out["uav_range_error_final_max_m"] < 0.05 and out["radio_delivered"] > 0
    _, deaf = _run("ch2-cooperative-3", COOP_S, over=(("radio", (("loss", 0.999),)),))
    assert deaf["uav_phase_error_final_deg"] > 10.0


def test_a_uav_summary_leaves_out_what_does_not_apply_to_uavs():
    """No virtual simulator, no velocity matching, no flocking lattice: those metrics are NaN
    (null in the JSON), not 0 or a number that reads as a result; the ones that do apply
    (separations, radio, connectivity) are there."""
    _, out = _run("ch2-cooperative-3", 20.0)
    for key in ua.NOT_APPLICABLE:
        assert math.isnan(out[key]), key
    assert out["min_robot_distance_m"] > 0 and out["radio_delivered"] > 0 and out["final_components"] == 1
    _, robots = _run("ch4-flock-30", 12.0, over=(("run", (("robots", 5),)),))
    assert all(math.isfinite(robots[key]) for key in ua.NOT_APPLICABLE)  # the unicycles keep them


def test_latency_grows_the_phase_error_unless_phases_are_carried_forward():
    """Beyond the thesis: 50 % loss and 1 s latency cost little when a neighbour's phase is carried
    forward at its reported rate; taken as it arrives, the stale phase leaves a standing error."""
    radio = ("radio", (("loss", 0.5), ("latency_ms", 1000.0)))
    _, fwd = _run("ch2-cooperative-3", COOP_S, over=(radio,))
    _, stale = _run("ch2-cooperative-3", COOP_S, over=(radio, ("uavs", (("extrapolate_phases", False),))))
    assert fwd["radio_dropped_loss"] > 0 and fwd["radio_latency_p50_ms"] == 1000.0
    assert fwd["uav_phase_error_final_max_deg"] < 1.0
    assert stale["uav_phase_error_final_deg"] > 5.0 and stale["uav_phase_settled_s"] == math.inf


def test_the_chapter2_study_end_to_end(tmp_path):
    """`fleet study chapter2`: every row runs and loads; a second call resumes (runs nothing)."""
    rep = studies.chapter2(tmp_path / "c2", seeds=[0], duration_s=1.0)
    assert [r["change"] for r in rep["rows"]] == [label for label, _, _ in studies.CH2_ROWS]
    coop = [r for r in rep["rows"] if r["scenario"] == "ch2-cooperative-3"]
    assert coop and all(isinstance(r["final phase error (deg)"], float) for r in coop)
    assert all(r["final phase error (deg)"] == "-" for r in rep["rows"] if r not in coop)
    again = studies.chapter2(tmp_path / "c2", seeds=[0], duration_s=1.0)
    assert json.dumps(again["rows"], default=str) == json.dumps(rep["rows"], default=str)


# ----------------------------------------------------------------------------- over Zenoh


def test_a_zenoh_lockstep_run_of_uavs_equals_the_in_process_run(tmp_path):
    """Processes, the radio with loss and latency, the collector's record: the same numbers."""
    args = ["--duration-s", "8", "--loss", "0.2", "--latency-ms", "200", "--no-record"]
    r = subprocess.run(
        [*LAUNCH, "ch2-cooperative-3", *args, "--out", str(tmp_path / "z")], capture_output=True, text=True, timeout=600
    )
    assert r.returncode == 0, r.stderr
    z = json.loads((tmp_path / "z" / "summary.json").read_text())
    s = sc.load("ch2-cooperative-3").replace(run={"duration_s": 8.0}, radio={"loss": 0.2, "latency_ms": 200.0})
    ref = metrics.compute(inproc.run(s, 0)[0])
    assert z["trajectory_sha256"] == ref["trajectory_sha256"]
    for key in ("uav_range_error_final_m", "uav_phase_error_final_deg", "uav_eta_r_final_max_deg", "radio_delivered"):
        assert z[key] == ref[key], key
    assert z["robots_crashed"] == 0 and z["malformed_dropped"] == 0 and z["processes"] == 5
    logs = sorted(p.name for p in (tmp_path / "z").glob("*.log"))
    assert logs == sorted(["target.log", "positioning.log"] + [f"uav-{i}.log" for i in range(3)])
