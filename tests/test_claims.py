"""Regression against the dissertation's Chapter 4 claims (Section 4.4, Figs 4.5-4.8).

Full-length in-process runs (lockstep, fixed seeds, so deterministic), the slowest tests of
the suite: they are computed once, in parallel on all cores, and shared by the tests. Two
seeds here; the same criteria over seeds 0-4 are the README's table
(``fleet bench claims --seeds 0-4``).
"""

from functools import cache

import numpy as np
import pins
import pytest
from acceptance import assert_flocks_safely

from fleet import scenario
from fleet.runtime import inproc

SEEDS = (0, 1)
THESIS_L1 = {
    "inner": {"l1_v": {"m": 2.0, "c": 30.0, "gamma": 1000.0}, "l1_w": {"m": 2.0, "c": 25.0, "gamma": 1000.0}},
    "run": {"robots": 10, "duration_s": 20.0},
}
HETERO_SHORT = {"run": {"duration_s": 20.0}}  # pinned only: a third of its length is enough
JOBS = (  # the costliest first, so that the workers finish together
    [("ch4-flock-30", None, k) for k in SEEDS]
    + [("ch4-naive-30", None, k) for k in SEEDS]
    + [("ch4-ideal-30", None, 0), ("ch4-turn-20", None, 0), ("ch4-hetero-30", HETERO_SHORT, 0)]
    + [("testbed", None, k) for k in SEEDS]
    + [("ch4-flock-30", THESIS_L1, 0)]
)


@cache
def _all() -> dict:
    results = inproc.sweep(JOBS, sample_every_s=pins.EVERY_S)
    return {(name, seed, over is THESIS_L1): r for (name, over, seed), r in zip(JOBS, results)}


def _run(name: str, seed: int, variant: bool = False):
    return scenario.load(name), _all()[(name, seed, variant)]


@pytest.mark.slow
@pytest.mark.parametrize("seed", SEEDS)
def test_c_l1_cascade_flocks_without_collisions(seed):
    """Claim (c), Figs 4.6-4.7: 30 robots, slow dynamics and disturbances."""
    s, mt = _run("ch4-flock-30", seed)
    assert_flocks_safely(s, mt)
    # velocities aligned with the target's (Fig 4.7, third panel)
    assert mt["final_heading_mismatch_rad"] < 0.05


@pytest.mark.slow
@pytest.mark.parametrize("seed", SEEDS)
def test_b_ideal_integrator_design_on_slow_dynamics_is_clearly_worse(seed):
    """Claim (b), Fig 4.5(b): collisions, or robots leave the d_e tube around their simulators.

    Measured: no contact in seeds 0-4, but every run leaves the tube (so the collision-free
    guarantee is gone) with 4-6x the L1 design's RMS tracking error.
    """
    s, mt = _run("ch4-naive-30", seed)
    _, l1 = _run("ch4-flock-30", seed)
    collided = mt["collisions_robot_robot"] + mt["collisions_robot_target"] > 0
    assert collided or mt["max_tracking_error_m"] > s.design.d_e_m
    assert mt["rms_tracking_error_m"] > 3 * l1["rms_tracking_error_m"]
    assert mt["min_robot_distance_m"] < l1["min_robot_distance_m"]


@pytest.mark.slow
def test_a_ideal_integrator_design_on_ideal_integrators_is_perfect():
    """Claim (a), Fig 4.5(a)."""
    s, mt = _run("ch4-ideal-30", 0)
    assert mt["collisions_robot_robot"] == 0 and mt["collisions_robot_target"] == 0
    assert mt["max_tracking_error_m"] < s.design.d_e_m
    assert mt["final_components"] == 1


@pytest.mark.slow
def test_d_flock_follows_the_turn():
    """Claim (d), Fig 4.8: the target turns 0 -> pi/4 at t = 15 s; 20 robots follow."""
    s, mt = _run("ch4-turn-20", 0)
    assert mt["collisions_robot_robot"] == 0 and mt["collisions_robot_target"] == 0
    assert mt["final_components"] == 1
    truth, target = np.array(mt["final_truth"]), np.array(mt["final_target"])
    heading = np.angle(np.mean(np.exp(1j * truth[:, 2])))
    assert heading == pytest.approx(np.pi / 4, abs=0.05)
    # the flock stays around the target after the turn
    assert np.linalg.norm(truth[:, :2] - target[:2], axis=1).max() < 4 * s.flocking.R_d_m


@pytest.mark.slow
def test_thesis_printed_l1_values_lose_the_simulators():
    """The printed m = 2, c = 30/25, Gamma = 10^3 satisfy (4.15)-(4.16) but are too slow for the
    Kanayama loop: robots drift away from their simulators (why the scenarios choose others)."""
    s, mt = _run("ch4-flock-30", 0, variant=True)
    assert mt["max_tracking_error_m"] > 3 * s.design.d_e_m


@pytest.mark.slow
@pytest.mark.parametrize("seed", SEEDS)
def test_testbed_with_cameras_is_collision_free_and_within_d_e(seed):
    """Section 4.5 setting: four ceiling cameras, Kalman pose estimate, L1 inner loop."""
    s, mt = _run("testbed", seed)
    assert s.positioning.mode == "cameras"
    assert mt["collisions_robot_robot"] == 0 and mt["collisions_robot_target"] == 0
    assert mt["max_tracking_error_m"] < s.design.d_e_m
    assert mt["min_simulator_distance_m"] >= s.flocking.r_c_m
    assert mt["est_pos_error_max_m"] < 0.05 and mt["dead_reckoning_fraction"] < 0.01


@pytest.mark.slow
@pytest.mark.parametrize("key", [k for k in pins.JOBS if k.count("/") == 1])
def test_trajectories_are_pinned(key):
    """Behaviour is unchanged: every built-in robot scenario's trajectory, every 10 s, within
    1e-6 (tests/pins.py says why not bit for bit)."""
    robots = [n for n in scenario.builtin_names() if scenario.load(n).run.vehicle == "robot"]
    assert sorted({k.split("/")[0] for k in pins.JOBS}) == robots  # the Chapter 3 agents: tests/test_ch3_fleet.py
    name, seed = key.split("/")
    assert pins.JOBS[key] == (name, HETERO_SHORT if name == "ch4-hetero-30" else None, int(seed))
    assert pins.differences(key, _run(name, int(seed))[1]["truth_samples"]) == []


def test_sweep_equals_sequential_runs():
    jobs = [("ch4-flock-30", {"run": {"robots": 4, "duration_s": 2.0}}, k) for k in (0, 1)]
    par = inproc.sweep(jobs, workers=2)
    seq = [inproc.run_metrics(*j) for j in jobs]
    assert [p["trajectory_sha256"] for p in par] == [q["trajectory_sha256"] for q in seq]
