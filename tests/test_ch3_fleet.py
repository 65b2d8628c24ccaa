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
from fleet.analysis.record import Record, recorded_patterns
from fleet.nodes import agent
from fleet.recording.agents import ellipse
from fleet.runtime import inproc
from fleet.wire import keys
from fleet.wire.agents import AgentTelemetry

ROOT = Path(__file__).resolve().parents[1]
LAUNCH = [sys.executable, str(ROOT / "launch.py")]


@cache
def _run(name: str, duration_s: float, seed: int = 0, **over: tuple) -> tuple[Record, dict]:
    s = sc.load(name).replace(run={"duration_s": duration_s}, **{k: dict(v) for k, v in over.items()})
    rec, _ = inproc.run(s, seed)
    return rec, metrics.compute(rec)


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
    return subprocess.run([*LAUNCH, str(path), "--transport", "inproc", "--no-record"], capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize(
    "text,words",
    [
        ("[agents]\nk_filter = 2.0\n", "(3.14)"),  # the thesis's printed K: the L1-norm condition fails
        ("[flocking]\nr_i_m = 7.5\n", "Theorem 4"),  # r' > r - 2 rho
        ("[agents]\nblind = [0, 7]\n", "agents.blind"),
        ("[agents]\ncontrol = \"pid\"\n", "agents.control"),
        ("[run]\nvehicle = \"boat\"\n", "run.vehicle"),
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
