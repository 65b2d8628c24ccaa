"""``fleet sweep``: a grid equals its single runs, survives Ctrl-C and resumes."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest
from procs import still_running

from fleet import cli
from fleet import scenario as sc
from fleet.lab import sweep as sw
from fleet.runtime import inproc

ROOT = Path(__file__).resolve().parents[1]
SMALL = ["--set", "run.robots=3", "--set", "run.duration_s=1"]
GRID = ["--set", "radio.loss=0,0.3", "--set", "inner.kind=l1,pi,proportional"]


def test_parse_set_and_its_errors():
    p = sw.parse_set("inner.l1_v.m=2,5.5,x")
    assert p.path == ("inner", "l1_v", "m") and p.values == (2, 5.5, "x")
    assert sw.parse_set("run.robots=true").values == (True,)
    for bad in ("radio.loss", "loss=0.1", "radio.loss="):
        with pytest.raises(sw.SweepError):
            sw.parse_set(bad)
    with pytest.raises(sw.SweepError, match="radio.loss=2"):
        sw.check("ch4-flock-30", [sw.parse_set("radio.loss=0.1,2")])


def test_a_grid_of_2_x_3_values_x_3_seeds_equals_the_18_single_runs(tmp_path, capsys):
    out = tmp_path / "grid"
    assert cli.main(["sweep", "ch4-flock-30", *SMALL, *GRID, "--seeds", "0-2", "--jobs", "2", "--out", str(out)]) == 0
    rows = json.loads((out / "results.json").read_text())
    assert len(rows) == 18
    with open(out / "results.csv") as f:
        table = list(csv.DictReader(f))
    assert len(table) == 18 and list(table[0])[:4] == ["run.robots", "run.duration_s", "radio.loss", "inner.kind"]
    base = sc.load("ch4-flock-30")
    for r in rows:
        p, summ = r["params"], r["summary"]
        s = base.replace(run={"robots": 3, "duration_s": 1.0}, radio={"loss": p["radio.loss"]}, inner={"kind": p["inner.kind"]})
        rec, _ = inproc.run(s, summ["seed"])
        assert summ["trajectory_sha256"] == rec.sha256()
    assert len({r["summary"]["trajectory_sha256"] for r in rows}) >= 9  # every inner loop and seed differs
    assert "| radio.loss | inner.kind |" in capsys.readouterr().out.replace("| run.robots | run.duration_s ", "")


def test_resume_runs_only_the_missing_points(tmp_path, monkeypatch):
    out = tmp_path / "resume"
    params = [sw.parse_set("run.robots=2"), sw.parse_set("run.duration_s=0.5"), sw.parse_set("radio.loss=0,0.5")]
    full = sw.sweep("ch4-flock-30", params, [0, 1], out)
    lines = (out / sw.RUNS_FILE).read_text().splitlines()
    (out / sw.RUNS_FILE).write_text("\n".join(lines[:1]) + "\n" + lines[1][:10])  # one run kept, one cut mid-line
    calls = []
    real = sw.run_one
    monkeypatch.setattr(sw, "run_one", lambda *a: calls.append(a) or real(*a))
    again = sw.sweep("ch4-flock-30", params, [0, 1], out)
    assert len(calls) == 3
    assert [r["params"] for r in again] == [r["params"] for r in full]
    assert [r["summary"]["trajectory_sha256"] for r in again] == [r["summary"]["trajectory_sha256"] for r in full]


def test_ctrl_c_stops_a_sweep_that_then_resumes(tmp_path):
    out = tmp_path / "cc"
    cmd = [
        sys.executable,
        "-m",
        "fleet.cli",
        "sweep",
        "ch4-flock-30",
        "--set",
        "run.robots=10",
        "--set",
        "run.duration_s=4",
        "--set",
        "radio.loss=0,0.1,0.2,0.3",
        "--seeds",
        "0-1",
        "--jobs",
        "2",
        "--out",
        str(out),
    ]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 300
        while time.monotonic() < deadline and not ((out / sw.RUNS_FILE).exists() and (out / sw.RUNS_FILE).read_text().strip()):
            time.sleep(0.2)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, err
    kept = len((out / sw.RUNS_FILE).read_text().splitlines())
    assert 1 <= kept < 8
    r = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    assert f"sweep: {kept}/8 runs" in r.stderr  # it started from what was there
    assert len(json.loads((out / "results.json").read_text())) == 8


def test_fleet_plot_draws_a_sweep(tmp_path, capsys):
    out = tmp_path / "p"
    args = ["--set", "run.robots=2", "--set", "run.duration_s=0.5", "--set", "radio.loss=0,0.5", "--set", "inner.kind=l1,pi"]
    assert cli.main(["sweep", "ch4-flock-30", *args, "--seeds", "0-1", "--out", str(out)]) == 0
    assert cli.main(["plot", str(out), "--metric", "min_robot_distance_m"]) == 0
    png = out / "plots" / "min_robot_distance_m-vs-radio.loss.png"
    assert png.exists() and png.read_bytes()[:4] == b"\x89PNG"
    assert cli.main(["plot", str(out), "--x", "radio.range"]) == 2  # not a parameter: one line, exit 2


@pytest.mark.slow
def test_a_sweep_over_zenoh_equals_the_same_sweep_in_process(tmp_path):
    args = ["--set", "run.robots=2", "--set", "run.duration_s=1", "--set", "radio.loss=0,0.5", "--seeds", "0", "--jobs", "2"]
    assert cli.main(["sweep", "ch4-flock-30", *args, "--out", str(tmp_path / "z"), "--transport", "zenoh"]) == 0
    assert cli.main(["sweep", "ch4-flock-30", *args, "--out", str(tmp_path / "i")]) == 0
    z, i = (json.loads((tmp_path / d / "results.json").read_text()) for d in ("z", "i"))
    assert [r["summary"]["transport"] for r in z] == ["zenoh", "zenoh"]
    assert [r["summary"]["trajectory_sha256"] for r in z] == [r["summary"]["trajectory_sha256"] for r in i]
    assert len(list((tmp_path / "z" / "runs").glob("*/nodes.json"))) == 2  # each run's own directory


def _children(pid: int) -> set[int]:
    try:
        return {int(c) for c in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()}
    except OSError:
        return set()


def _cmdline(pid: int) -> bytes:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return b""


@contextmanager
def _pool_of(proc: subprocess.Popen) -> Iterator[set[int]]:
    """The (two) spawned pool workers of ``proc``, a couple of seconds into their runs; on the
    way out ``proc`` and every worker still running are killed, whatever the test found."""
    workers: set[int] = set()
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and len(workers) < 2:
            workers = {c for c in _children(proc.pid) if b"spawn_main" in _cmdline(c)}
            time.sleep(0.2)
        assert len(workers) >= 2, "the sweep never started its workers"
        time.sleep(2.0)  # into their runs (a 600 s run of 30 robots takes minutes)
        yield workers
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        for w in still_running(workers):
            os.kill(w, signal.SIGKILL)


def test_sigterm_stops_a_sweep_and_its_workers(tmp_path):
    """SIGTERM to the sweep alone (not its process group, as a service manager or a job
    scheduler sends it): exit code 143, and the workers with their runs in flight stop too,
    instead of running on after their parent."""
    out = tmp_path / "t"
    cmd = [sys.executable, "-m", "fleet.cli", "sweep", "ch4-flock-30", "--set", "run.robots=30", "--set", "run.duration_s=600"]
    cmd += ["--set", "radio.loss=0,0.1,0.2", "--seeds", "0", "--jobs", "2", "--out", str(out)]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    with _pool_of(proc) as workers:
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=120)
        assert proc.returncode == 143, err
        assert not still_running(workers, 60), "a worker outlived the sweep"
        assert not (out / sw.RUNS_FILE).exists() or not (out / sw.RUNS_FILE).read_text().strip()  # nothing half-done


def test_in_process_sweep_workers_end_with_their_parent_even_killed():
    """``inproc.sweep`` (the claims benchmark's and the pins' pool): SIGKILL of the parent,
    which can run no clean-up, still ends its workers and their runs in flight."""
    code = (
        "from fleet.runtime import inproc\n"
        "inproc.sweep([('ch4-flock-30', {'run': {'duration_s': 600.0}}, s) for s in (0, 1)], workers=2)\n"
    )
    proc = subprocess.Popen([sys.executable, "-c", code], cwd=ROOT, start_new_session=True)
    with _pool_of(proc) as workers:
        proc.kill()
        proc.wait()
        assert not still_running(workers, 60), "a worker outlived its killed parent"


@pytest.mark.parametrize("cmd", [["sweep", "ch4-flock-30", "--seeds", "0"], ["study", "sampled"]])
def test_an_output_directory_that_cannot_be_made_is_a_one_line_error(cmd, tmp_path, capsys):
    (tmp_path / "f").write_text("")
    assert cli.main([*cmd, "--out", str(tmp_path / "f" / "out")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: cannot create the output directory") and err.count("\n") == 1
