"""The record of a run: ids and ticks from the wire are range-checked, and an interrupted
run's record keeps every array, fix ages included."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from fleet import scenario as sc
from fleet.analysis import summary as report
from fleet.analysis.estimation import estimation_summary
from fleet.analysis.record import FLOATS_PER_ROBOT_TICK, Record, fits, newest_stats
from fleet.runtime import inproc
from fleet.wire import messages as m


def _run(name: str, robots: int, duration_s: float) -> Record:
    s = sc.load(name).replace(run={"robots": robots, "duration_s": duration_s})
    rec, _ = inproc.run(s, 0)
    return rec


def test_ids_and_ticks_outside_the_run_are_refused_and_change_nothing():
    """A Truth or Telemetry whose robot id or tick lies outside the run (only an impostor
    sends those) is refused: robot -1 once wrote the last row (numpy's negative index)."""
    rec = _run("ch4-flock-30", 3, 0.5)
    before = rec.sha256()
    T, N = rec.truth.shape[:2]
    bad = [
        m.Truth(-1, 1, 0.05, 9.0, 9.0, 0.0, 0.0, 0.0),
        m.Truth(N, 1, 0.05, 9.0, 9.0, 0.0, 0.0, 0.0),
        m.Truth(0, -1, 0.05, 9.0, 9.0, 0.0, 0.0, 0.0),
        m.Truth(0, T, 0.05, 9.0, 9.0, 0.0, 0.0, 0.0),
        m.Telemetry(-2, 1, 0.05, *([0.0] * 14), 0, 0.0, 0, 0),
        m.TargetState(-1, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
        m.RadioStats(-1, 0, 0, 0, 0, 0, 0, 0, 0, ()),
    ]
    assert rec.observe(bad) == len(bad)
    assert rec.sha256() == before and -1 not in rec.stats


def test_an_interrupted_runs_summary_keeps_its_fix_ages():
    """The testbed (cameras, so fix ages) cut at tick 20: fix-age statistics and the
    dead-reckoning fraction survive, computed on the ticks that ran."""
    rec = _run("testbed", 2, 2.0)
    cut = rec.truncated(20)
    assert cut.s.ticks == 20 and cut.truth.shape[0] == cut.fix_age.shape[0] == 21
    summ = report.summary(cut, transport="zenoh", clock="lockstep", seed=0, wall_s=1.0)
    for key in ("fix_age_mean_s", "fix_age_p95_s", "fix_age_max_s", "dead_reckoning_fraction"):
        assert key in summ and math.isfinite(summ[key])
    assert summ["fix_age_max_s"] == estimation_summary(cut, rec.fix_age[:21])["fix_age_max_s"]
    assert rec.truncated(rec.s.ticks) is rec
    assert rec.truncated(0).s.run.duration_s == 0.0  # stopped before its first tick


def test_the_final_radio_report_wins():
    a, b, final = (m.RadioStats(0, k, k, 0, 0, 0, 0, 0, 0, ()) for k in (20, 40, -1))
    assert newest_stats(None, a) is a and newest_stats(a, b) is b and newest_stats(b, a) is b
    assert newest_stats(b, final) is final and newest_stats(final, b) is final
    assert np.isfinite(a.sent)


def test_a_record_that_would_not_fit_in_memory_is_refused_before_the_run():
    s = sc.load("ch4-flock-30")
    need = (s.ticks + 1) * s.run.robots * FLOATS_PER_ROBOT_TICK * 8
    fits(s, memory_bytes=2 * need)  # exactly half: fits
    with pytest.raises(sc.ScenarioError, match=r"run.duration_s = 60 s with 30 robots: the run's record would need"):
        fits(s, memory_bytes=2 * need - 1)
    fits(s)  # the default scenario on this machine


def test_a_run_too_long_for_this_machine_is_a_one_line_error_and_creates_nothing(tmp_path):
    root = Path(__file__).resolve().parents[1]
    for transport in ("zenoh", "inproc"):
        out = tmp_path / transport
        cmd = [sys.executable, str(root / "launch.py"), "--duration-s", "1e12", "--transport", transport, "--out", str(out)]
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
        assert r.returncode == 2, r.stderr
        assert len(r.stderr.strip().splitlines()) == 1 and "PiB" in r.stderr and "Traceback" not in r.stderr
        assert not out.exists()
