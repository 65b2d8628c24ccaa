"""Regression against the dissertation's Chapter 4 claims (Section 4.4, Figs 4.5-4.8).

These are full-length in-process runs (lockstep, fixed seeds): deterministic, and the
slowest tests of the suite (a few minutes on 2 cores).
"""

from functools import cache

import numpy as np
import pytest

from fleet import inproc, metrics, scenario

SEEDS = range(5)


@cache
def _run(name: str, seed: int):
    s = scenario.load(name)
    rec, _ = inproc.run(s, seed)
    return s, rec, metrics.compute(rec)


@pytest.mark.slow
@pytest.mark.parametrize("seed", SEEDS)
def test_c_l1_cascade_flocks_without_collisions(seed):
    """Claim (c), Figs 4.6-4.7: 30 robots, slow dynamics and disturbances."""
    s, rec, mt = _run("ch4-flock-30", seed)
    assert mt["collisions_robot_robot"] == 0 and mt["collisions_robot_target"] == 0
    assert mt["min_simulator_distance_m"] >= s.flocking.r_c_m
    assert mt["final_components"] == 1
    assert mt["final_speed_mismatch_mps"] < 0.05 * s.target.speed_mps
    assert mt["max_tracking_error_m"] < s.design.d_e_m
    assert s.flocking.r_i_m <= s.radio.range_m - 2 * s.design.d_e_m
    # velocities aligned with the target's (Fig 4.7, third panel)
    assert mt["final_heading_mismatch_rad"] < 0.05


@pytest.mark.slow
@pytest.mark.parametrize("seed", SEEDS)
def test_b_ideal_integrator_design_on_slow_dynamics_is_clearly_worse(seed):
    """Claim (b), Fig 4.5(b): collisions, or robots leave the d_e tube around their simulators.

    Measured: no contact in seeds 0-4, but every run leaves the tube (so the collision-free
    guarantee is gone) with 4-6x the L1 design's RMS tracking error.
    """
    s, _, mt = _run("ch4-naive-30", seed)
    _, _, l1 = _run("ch4-flock-30", seed)
    collided = mt["collisions_robot_robot"] + mt["collisions_robot_target"] > 0
    assert collided or mt["max_tracking_error_m"] > s.design.d_e_m
    assert mt["rms_tracking_error_m"] > 3 * l1["rms_tracking_error_m"]
    assert mt["min_robot_distance_m"] < l1["min_robot_distance_m"]


@pytest.mark.slow
def test_a_ideal_integrator_design_on_ideal_integrators_is_perfect():
    """Claim (a), Fig 4.5(a)."""
    s, _, mt = _run("ch4-ideal-30", 0)
    assert mt["collisions_robot_robot"] == 0 and mt["collisions_robot_target"] == 0
    assert mt["max_tracking_error_m"] < s.design.d_e_m
    assert mt["final_components"] == 1


@pytest.mark.slow
def test_d_flock_follows_the_turn():
    """Claim (d), Fig 4.8: the target turns 0 -> pi/4 at t = 15 s; 20 robots follow."""
    s, rec, mt = _run("ch4-turn-20", 0)
    assert mt["collisions_robot_robot"] == 0 and mt["collisions_robot_target"] == 0
    assert mt["final_components"] == 1
    k = rec.truth.shape[0] - 1
    heading = np.angle(np.mean(np.exp(1j * rec.truth[k, :, 2])))
    assert heading == pytest.approx(np.pi / 4, abs=0.05)
    # the flock stays around the target after the turn
    d = np.linalg.norm(rec.truth[k, :, :2] - rec.target[k, :2], axis=1)
    assert d.max() < 4 * s.flocking.R_d_m


@pytest.mark.slow
def test_thesis_printed_l1_values_lose_the_simulators():
    """The printed m = 2, c = 30/25, Gamma = 10^3 satisfy (4.15)-(4.16) but are too slow for the
    Kanayama loop: robots drift away from their simulators (why the scenarios choose others)."""
    s = scenario.load("ch4-flock-30")
    s = s.replace(inner={"l1_v": {"m": 2.0, "c": 30.0, "gamma": 1000.0}, "l1_w": {"m": 2.0, "c": 25.0, "gamma": 1000.0}},
                  run={"robots": 10, "duration_s": 20.0})
    rec, _ = inproc.run(s, 0)
    mt = metrics.compute(rec)
    assert mt["max_tracking_error_m"] > 3 * s.design.d_e_m


@pytest.mark.slow
@pytest.mark.parametrize("seed", SEEDS)
def test_testbed_with_cameras_is_collision_free_and_within_d_e(seed):
    """Section 4.5 setting: four ceiling cameras, Kalman pose estimate, L1 inner loop."""
    s, _, mt = _run("testbed", seed)
    assert s.positioning.mode == "cameras"
    assert mt["collisions_robot_robot"] == 0 and mt["collisions_robot_target"] == 0
    assert mt["max_tracking_error_m"] < s.design.d_e_m
    assert mt["min_simulator_distance_m"] >= s.flocking.r_c_m
    assert mt["est_pos_error_max_m"] < 0.05 and mt["dead_reckoning_fraction"] < 0.01
