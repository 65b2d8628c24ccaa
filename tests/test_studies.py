"""The inner-loop studies (fleet study ...): their science on one channel, and every study
end to end at a tiny size (the README's tables come from the full-size commands)."""

from __future__ import annotations

import json

import pytest

from fleet import cli
from fleet import scenario as sc
from fleet.lab import studies


def _channel(design: dict, period_s: float) -> studies.ChannelRun:
    return studies.channel_run(sc.load("ch4-flock-30").replace(inner={**design, "period_s": period_s}))


def test_the_piecewise_laws_error_grows_with_the_period_and_the_naive_law_breaks():
    """The standard piecewise-constant law's bias grows with m T_s (monotone in T_s); the
    continuous law with Gamma = 1e4 sampled naively at 20 ms is unstable (the channel
    saturates), while the piecewise law there still tracks within 0.25 m/s."""
    pw = [_channel(studies.SAMPLED_DESIGNS["L1, piecewise-constant law"], T).max_error for T in studies.PERIODS_S]
    assert all(a < b for a, b in zip(pw, pw[1:]))
    naive = studies.SAMPLED_DESIGNS["L1, continuous law sampled naively"]
    assert _channel(naive, 0.005).max_error < 0.05 and _channel(naive, 0.02).max_error > 1.0
    assert pw[studies.PERIODS_S.index(0.02)] < 0.25


def test_study_a_end_to_end(tmp_path, capsys):
    assert cli.main(["study", "sampled", "--out", str(tmp_path), "--robots", "3", "--duration-s", "6"]) == 0
    rep = json.loads((tmp_path / "study.json").read_text())
    assert len(rep["fleet"]) == len(rep["channel"]) == 3 * len(studies.PERIODS_S)
    assert set(rep["largest_in_tube"]) == set(studies.SAMPLED_DESIGNS)
    for row in rep["fleet"]:
        assert row["in the d_e tube"] == (row["max tracking error (m)"] < rep["d_e_m"])
    assert "Largest T_s within the d_e tube" in capsys.readouterr().out


@pytest.mark.slow
def test_study_b_and_the_naive_regime_end_to_end(tmp_path):
    rb = studies.robustness(tmp_path / "b", seeds=[0], jobs=2, robots=3, duration_s=2.0)
    assert len(rb["rows"]) == len(studies.STRESSES) * len(studies.ROBUST_DESIGNS)
    nv = studies.naive_regime(tmp_path / "n", seeds=[0], jobs=2, robots=3, duration_s=2.0)
    assert len(nv["rows"]) == len(studies.NAIVE_GAINS) * len(studies.NAIVE_BODIES_M) * len(studies.NAIVE_BOXES_M)
    again = studies.naive_regime(tmp_path / "n", seeds=[0], jobs=2, robots=3, duration_s=2.0)  # resumed: nothing runs
    assert json.dumps(again["rows"]) == json.dumps(nv["rows"])


def test_the_chapter3_study_end_to_end(tmp_path):
    rep = studies.chapter3(tmp_path / "c3", seeds=[0], jobs=2, duration_s=1.0)
    assert [r["change"] for r in rep["rows"]] == [label for label, _, _ in studies.CH3_ROWS]
    naive, l1 = rep["rows"][0], rep["rows"][1]
    assert naive["estimate converged (s, max)"] == "told"  # the naive agents are told the target
    assert isinstance(l1["estimate converged (s, max)"], float)
    assert l1["max ||q - q_id|| (m)"] > 0 and naive["max ||q - q_id|| (m)"] == 0  # no cascade: q_id is q
    again = studies.chapter3(tmp_path / "c3", seeds=[0], jobs=2, duration_s=1.0)  # resumed: nothing runs
    assert json.dumps(again["rows"]) == json.dumps(rep["rows"])


def test_the_envelope_study_end_to_end(tmp_path, capsys):
    """Every cell of the envelope, its worst case over the seeds and the guarantees held in
    all of them; the runs are ``fleet sweep``'s own (a sweep of the same grid resumes them)."""
    args = ["--robots", "4", "--duration-s", "2", "--seeds", "0"]
    assert cli.main(["study", "envelope", "--out", str(tmp_path), *args]) == 0
    rep = json.loads((tmp_path / "study.json").read_text())
    cells = len(studies.ENVELOPE_LOSS) * len(studies.ENVELOPE_LATENCY_MS) + 4
    assert len(rep["rows"]) == cells and "guarantees held" in capsys.readouterr().out
    s = sc.load("ch4-flock-30")
    for row in rep["rows"]:
        held = row["guarantees held"].split(", ")
        assert ("r_c" in held) == (row["min simulator distance (m)"] >= s.flocking.r_c_m)
        assert ("contact" in held) == (row["contacts"] == 0)
        assert ("d_e" in held) == (row["max tracking error (m)"] <= s.design.d_e_m)
    runs = (tmp_path / "bernoulli" / "runs.jsonl").read_text()
    sweep = ["sweep", "ch4-flock-30", "--set", "run.robots=4", "--set", "run.duration_s=2.0", "--set"]
    sweep += ["radio.loss=0,0.1,0.3,0.5,0.7", "--set", "radio.latency_ms=0,50,200,500", "--seeds", "0"]
    assert cli.main([*sweep, "--out", str(tmp_path / "bernoulli")]) == 0
    assert (tmp_path / "bernoulli" / "runs.jsonl").read_text() == runs  # nothing was run again
