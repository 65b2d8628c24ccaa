"""Chapter 3 as a fleet: the double-integrator agents as a node kind on the same runtime.

The claims of Section 3.5 (in-process, lockstep, fixed seeds), the Zenoh run equal to the
in-process one, the design checks at load, and the seams the kind plugs into.
"""

from __future__ import annotations

import json
import subprocess
import sys
from functools import cache
from pathlib import Path

import numpy as np
import pytest

from fleet import scenario as sc
from fleet.analysis import metrics
from fleet.analysis.record import recorded_patterns
from fleet.nodes import agent
from fleet.recording.agents import ellipse
from fleet.runtime import inproc
from fleet.wire import keys
from fleet.wire.agents import AgentTelemetry

ROOT = Path(__file__).resolve().parents[1]
LAUNCH = [sys.executable, str(ROOT / "launch.py")]


# ----------------------------------------------------------------------------- the seams


def test_the_runtime_and_the_transports_never_name_the_agents():
    """The kind registers itself: no module of the runtime, the clock or the transports knows it."""
    for path in sorted((ROOT / "fleet" / "runtime").glob("*.py")):
        text = path.read_text()
        assert "agent" not in text.lower(), path.name


def test_the_collector_records_the_agents_topics_and_refuses_impostors():
    assert keys.AGENT_TELEMETRIES in recorded_patterns()
    s = sc.load("ch3-flock-4")
    rec, _ = inproc.run(s.replace(run={"duration_s": 0.1}), 0)
    assert np.isfinite(rec.sim[1:]).all()  # every agent reported its virtual agent every tick
    good = AgentTelemetry(1, 1, 0.05, *([0.0] * 15), 2, True)
    bad_id = AgentTelemetry(4, 1, 0.05, *([0.0] * 15), 2, True)  # the fleet has agents 0..3
    bad_tick = AgentTelemetry(0, 10**6, 0.05, *([0.0] * 15), 2, True)
    assert rec.observe([good, bad_id, bad_tick]) == 2
    assert rec.extra["target_estimate"][1, 1].tolist() == [0.0] * 4


def test_agents_start_apart_and_blind_agents_start_near_a_measuring_one():
    s = sc.load("ch3-flock-10")
    st = np.array(agent.initial_states(s, 3))
    q = st[:, :2]
    d = np.linalg.norm(q[:, None] - q[None], axis=-1) + 1e9 * np.eye(len(q))
    assert d.min() >= s.arena.init_min_separation_m
    seeing = [i for i in range(10) if i not in s.agents.blind]
    for b in s.agents.blind:
        assert d[b, seeing].min() <= s.agents.blind_near_m  # it hears a measuring agent at once
    assert np.all((st[:, 2] >= -2.0) & (st[:, 2] <= 1.0)) and np.all(np.abs(st[:, 3]) <= 2.0)


def test_the_covariance_ellipse_is_the_two_sigma_contour():
    p = np.array([[2.0, 0.6], [0.6, 0.5]])
    pts = ellipse(1.0, -2.0, p[0, 0], p[0, 1], p[1, 1]) - (1.0, -2.0)
    m2 = np.einsum("ij,jk,ik->i", pts, np.linalg.inv(p), pts)
    assert np.allclose(m2, 4.0) and np.allclose(pts[0], pts[-1])


# ----------------------------------------------------------------------------- checks at load


def _launch_bad(tmp_path: Path, text: str) -> subprocess.CompletedProcess[str]:
    path = tmp_path / "bad.toml"
    path.write_text('extends = "ch3-flock-4"\n' + text)
    return subprocess.run(
        [*LAUNCH, str(path), "--transport", "inproc", "--no-record"], capture_output=True, text=True, timeout=120
    )


@pytest.mark.parametrize(
    "text,words",
    [
        ("[agents]\nk_filter = 2.0\n", "(3.14)"),  # the thesis's printed K: the L1-norm condition fails
        ("[flocking]\nr_i_m = 7.5\n", "Theorem 4"),  # r' > r - 2 rho
        ("[agents]\nblind = [0, 7]\n", "agents.blind"),
        ('[agents]\ncontrol = "pid"\n', "agents.control"),
        ('[run]\nvehicle = "boat"\n', "run.vehicle"),
    ],
)
def test_a_bad_agent_design_is_refused_at_load_in_one_line(tmp_path, text, words):
    r = _launch_bad(tmp_path, text)
    assert r.returncode == 2, r.stderr
    assert words in r.stderr and len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr


def test_the_l1_condition_holds_for_the_scenarios_design_and_fails_for_a_slow_filter():
    s = sc.load("ch3-flock-4")
    assert 0.5 < agent.l1_norm_bound(s) < 1.0
    with pytest.raises(sc.ScenarioError, match="3.14"):
        s.replace(agents={"k_filter": 20.0})


# ----------------------------------------------------------------------------- Section 3.5's claims

CLAIM_S = 20.0  # long enough for the flock to form (Figs 3.6 and 3.8: by ~15 s)
DEAF = {"radio": {"loss": 0.999}}
LOSSY = {"radio": {"loss": 0.3, "latency_ms": 100.0}}
CLAIM_JOBS = {  # name, changes -> length: each as long as its claim needs (the L1 agents are costly)
    ("ch3-flock-10", ""): CLAIM_S,
    ("ch3-flock-4", ""): CLAIM_S,
    ("ch3-flock-10", "lossy"): CLAIM_S / 2,  # the clean run has converged by then
    ("ch3-naive-4", ""): CLAIM_S,
    ("ch3-flock-10", "deaf"): 5.0,  # without the radio nothing changes after the first guess
}


@cache
def _claims() -> dict:
    """Every claim run at once, on all cores (results equal to running them one by one)."""
    radio = {"": {}, "lossy": LOSSY, "deaf": DEAF}
    jobs = [(name, {"run": {"duration_s": d}, **radio[over]}, 0) for (name, over), d in CLAIM_JOBS.items()]
    return dict(zip(CLAIM_JOBS, inproc.sweep(jobs)))


def _claim(name: str, over: str = "") -> dict:
    return _claims()[(name, over)]


def test_without_l1_the_uncertain_agents_do_not_flock_and_links_break():
    """Figs 3.4-3.5: the ideal law (3.6) on the agents of Section 3.5.1 (real states broadcast)."""
    naive, l1 = _claim("ch3-naive-4"), _claim("ch3-flock-4")
    assert naive["final_velocity_mismatch_mps"] > 10 * l1["final_velocity_mismatch_mps"]
    assert naive["link_breaks"] >= 1 and naive["final_components"] > 1


def test_with_the_l1_cascade_four_agents_flock_and_estimate_the_target():
    """Fig 3.6: velocities converge to the target's, one flock, every estimate on the target."""
    out = _claim("ch3-flock-4")
    v_t = sc.load("ch3-flock-4").target.speed_mps
    assert out["final_components"] == 1
    assert out["final_velocity_mismatch_mps"] < 0.15 * v_t
    assert out["target_estimate_final_error_m"] < 0.5 and out["consensus_disagreement_final_m"] < 0.3


def test_blind_agents_learn_the_target_through_consensus_alone():
    """Figs 3.7-3.8: ten agents, four blind; the blind ones' estimates converge like the others'."""
    out = _claim("ch3-flock-10")
    assert out["final_components"] == 1 and out["collisions_robot_robot"] == 0
    assert out["target_estimate_final_error_blind_m"] < 0.5
    assert out["target_estimate_converged_s"] < CLAIM_S / 2
    # without the radio a blind agent has only its first guess: consensus is what carried it
    deaf = _claim("ch3-flock-10", "deaf")
    assert deaf["target_estimate_final_error_blind_m"] > 10 * out["target_estimate_final_error_blind_m"]


def test_loss_and_latency_delay_the_consensus():
    """Beyond the thesis: 30 % loss and 100 ms latency slow the estimates' convergence (the
    lossy run is half as long: by its end the clean run's estimates had long converged)."""
    clean = _claim("ch3-flock-10")
    lossy = _claim("ch3-flock-10", "lossy")
    assert lossy["radio_dropped_loss"] > 0 and lossy["radio_latency_p50_ms"] == 100.0
    assert lossy["consensus_disagreement_max_m"] >= clean["consensus_disagreement_max_m"]
    assert lossy["target_estimate_converged_s"] > clean["target_estimate_converged_s"]


# ----------------------------------------------------------------------------- over Zenoh


def test_a_zenoh_lockstep_run_of_agents_equals_the_in_process_run(tmp_path):
    """Processes, radio with loss and latency, the collector's record: the same numbers."""
    args = ["--duration-s", "2", "--loss", "0.2", "--latency-ms", "50", "--no-record"]
    r = subprocess.run([*LAUNCH, "ch3-flock-4", *args, "--out", str(tmp_path / "z")], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    z = json.loads((tmp_path / "z" / "summary.json").read_text())
    s = sc.load("ch3-flock-4").replace(run={"duration_s": 2.0}, radio={"loss": 0.2, "latency_ms": 50.0})
    ref = metrics.compute(inproc.run(s, 0)[0])
    assert z["trajectory_sha256"] == ref["trajectory_sha256"]
    for key in ("max_tracking_error_m", "target_estimate_error_rms_m", "consensus_disagreement_max_m", "radio_delivered"):
        assert z[key] == ref[key], key
    assert z["robots_crashed"] == 0 and z["malformed_dropped"] == 0 and z["processes"] == 6
    logs = sorted(p.name for p in (tmp_path / "z").glob("*.log"))
    assert logs == sorted(["target.log", "positioning.log"] + [f"agent-{i}.log" for i in range(4)])
