"""Robots living with the cameras: seams, a camera switched off, the service stopped."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from fleet import scenario as sc
from fleet.analysis.estimation import estimation_summary
from fleet.control.unicycle import arc
from fleet.nodes import canonical
from fleet.runtime import inproc
from fleet.sim import estimation as est
from fleet.wire import messages as m
from fleet.wire.messages import PoseFix
from positioning.cameras import calibrations
from positioning.service import PositioningNode
from positioning.spec import CameraEventSpec, CameraModelSpec, FilterSpec, OdometrySpec, PositioningSpec

ODO = dict(odo_speed_scale=1.03, odo_turn_scale=0.97, odo_turn_bias_rps=0.02)


def scenario(**positioning) -> sc.Scenario:
    base = sc.load("testbed")
    return base.with_section("positioning", PositioningSpec(mode="cameras", **positioning))


def drive(s: sc.Scenario, starts, speeds, seconds: float, p: est.EstimatorParams):
    """Scripted robots (``speeds(i, t) -> (v, w)``) under the positioning service.

    The same flow as a robot node: truth on exact arcs, odometry into the estimator every
    onboard step, the service's broadcast of tick k used at tick k + 1. Returns per tick
    and robot: truth (x, y), estimate (x, y), fix age, and the camera mask of each fix used.
    """
    node = PositioningNode(s, 0)
    tick, sub = s.run.tick_s, s.run.substeps
    h = tick / sub
    truth = [tuple(x) for x in starts]
    ests = [est.init(0.0, x, y, th, p) for x, y, th in starts]
    n, ticks = len(starts), int(round(seconds / tick))
    T, E, age = np.zeros((ticks, n, 2)), np.zeros((ticks, n, 2)), np.zeros((ticks, n))
    masks: list[list[int]] = [[] for _ in range(n)]
    inbox: list = []
    for k in range(ticks):
        out = node.tick(k, canonical(inbox))
        inbox = []
        for i in range(n):
            x, y, th = truth[i]
            for j in range(sub):
                v, w = speeds(i, k * tick + j * h)
                x, y, th = arc(x, y, th, v, w, h)
                ests[i] = est.propagate(ests[i], v, w, h, p)
            truth[i] = (x, y, th)
            inbox.append(m.Truth(i, k + 1, (k + 1) * tick, x, y, th, v, w))
        for msg in out:  # delivered at tick k + 1, before that tick's steps: here, after them
            if isinstance(msg, PoseFix):
                i = msg.robot_id
                if msg.capture_t_s > ests[i].last_fix_t:
                    masks[i].append(msg.cameras)
                ests[i] = est.apply_fix(ests[i], msg, p)
        for i in range(n):
            T[k, i] = truth[i][:2]
            E[k, i] = ests[i].x, ests[i].y
            age[k, i] = (k + 1) * tick - ests[i].last_fix_t
    return T, E, age, masks


def test_crossing_a_seam_keeps_a_continuous_estimate():
    # cameras 0 and 1 calibrated 1 cm apart (exaggerated), little pixel noise: what happens
    # to the estimate at the hand-over is visible above the noise
    s = scenario(camera=CameraModelSpec(pixel_noise_px=0.05, calibration_m=0.01, calibration_rad=0.0))
    c0, c1 = calibrations(s.positioning, 0)[:2]
    offset = math.hypot(c1.dx_m - c0.dx_m, c1.dy_m - c0.dy_m)
    assert offset > 0.006
    p = est.EstimatorParams(0.3, 0.3, kalman=True, **ODO)
    # straight from camera 0's tile (x < 0.15) into camera 1's (x > -0.15) at 0.3 m/s
    T, E, age, masks = drive(s, [(-1.0, -1.25, 0.0)], lambda i, t: (0.3, 0.0), 7.0, p)
    assert T[0, 0, 0] < -0.15 and T[-1, 0, 0] > 0.15
    seq = [mk for j, mk in enumerate(masks[0]) if j == 0 or mk != masks[0][j - 1]]
    assert seq == [0b01, 0b11, 0b10]  # camera 0, both in the seam, camera 1: no gap
    assert age[5:].max() < 0.2
    bias = E[:, 0] - T[:, 0]
    before, after = bias[T[:, 0, 0] < -0.3].mean(axis=0), bias[T[:, 0, 0] > 0.3].mean(axis=0)
    assert np.linalg.norm(after - before) > 0.8 * offset  # the estimate went over to camera 1...
    jump = np.linalg.norm(np.diff(bias, axis=0), axis=-1)[10:]  # (the first fix moves it into camera 0's frame)
    assert jump.max() < 0.25 * offset  # ...without a step: blended across the seam


def test_camera_off_robots_dead_reckon_and_recover():
    s = scenario(events=(CameraEventSpec(2.0, 0, False), CameraEventSpec(6.0, 0, True)))
    p = est.EstimatorParams(0.3, 0.3, kalman=True, **ODO)
    # robot 0 circles in camera 0's tile (r = 0.5 m), robot 1 in camera 3's
    starts = [(-1.25, -1.75, 0.0), (1.25, 0.75, 0.0)]
    T, E, age, _ = drive(s, starts, lambda i, t: (0.25, 0.5), 9.0, p)
    err = np.linalg.norm(E - T, axis=-1)
    k = lambda t: int(round(t / s.run.tick_s)) - 1  # noqa: E731
    assert err[k(1.0) : k(2.0), 0].max() < 0.01  # cameras on: mm-level (noise and calibration)
    assert age[k(5.9), 0] > 3.8  # camera 0 off: dead reckoning...
    assert 0.02 < err[k(5.9), 0] < 0.3  # ...drifting, gracefully (4 s, 3 % odometry errors)
    assert age[k(6.4) :, 0].max() < 0.2 and err[k(6.5) :, 0].max() < 0.01  # back within 0.5 s
    assert age[5:, 1].max() < 0.2 and err[:, 1].max() < 0.01  # camera 3 never missed robot 1


def test_service_outage_in_the_fleet():
    """Three testbed robots, the whole service down from 3 s to 6 s (5 % odometry errors)."""
    base = sc.load("testbed")
    s = dataclasses.replace(base, run=dataclasses.replace(base.run, robots=3, duration_s=8.0)).with_section(
        "positioning",
        PositioningSpec(
            mode="cameras",
            arena_x_m=(-4.0, 4.0),
            arena_y_m=(-4.0, 4.0),
            outages_s=((3.0, 6.0),),
            filter=FilterSpec(kind="kalman"),
            odometry=OdometrySpec(0.05, 0.05, 0.05),
        ),
    )
    sent_at: list[float] = []

    def on_tick(k, msgs):
        sent_at.extend({x.t_s for x in msgs if isinstance(x, PoseFix)})

    rec, _ = inproc.run(s, 0, on_tick=on_tick)
    age = rec.fix_age
    # fixes go out every tick but in the outage (and until the first detection after each
    # start is ready, one camera latency)
    gaps = [(a, b) for a, b in zip(sent_at, sent_at[1:]) if b - a > 1.5 * s.run.tick_s]
    assert sent_at[0] < 0.2 and len(gaps) == 1 and 2.9 < gaps[0][0] < 3.0 and 6.0 <= gaps[0][1] < 6.2, gaps
    assert np.all(age[119] > 2.9) and np.all(age[-20:] < 0.2)  # t = 5.95 s: 3 s without a fix
    err = np.linalg.norm(rec.est[:, :, :2] - rec.truth[:, :, :2], axis=-1)
    assert err[119].mean() > 2 * err[40:60].mean()  # drifted while the service was down...
    assert err[119].max() < 0.05  # ...gracefully
    assert err[-20:].max() < 0.01  # and recovered
    summ = estimation_summary(rec, age)
    assert 0.3 < summ["dead_reckoning_fraction"] < 0.42 and 2.9 < summ["fix_age_max_s"] < 3.3
    rec2, _ = inproc.run(s, 0)
    assert rec2.sha256() == rec.sha256()
    assert math.isfinite(summ["est_pos_error_rms_m"])
