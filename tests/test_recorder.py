"""Rerun recording: entities and timeline read back with Rerun's own reader, the record layer
rebuilds the run exactly, the radio replay matches the robots' counters, the sub-commands,
and recordings of interrupted runs stay readable."""

from __future__ import annotations

import collections
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from fleet import cli
from fleet import scenario as sc
from fleet.analysis import metrics
from fleet.analysis import summary as report
from fleet.recording import readback, tools
from fleet.recording import sink as recorder
from fleet.runtime import inproc
from fleet.wire import messages as m

ROOT = Path(__file__).resolve().parents[1]
N, DURATION_S = 5, 4.0


@pytest.fixture(scope="module")
def private_home(tmp_path_factory):
    """The rerun CLI writes its analytics config under HOME: give it our own, analytics off."""
    home = tmp_path_factory.mktemp("home")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("HOME", str(home))
        mp.setenv("XDG_CONFIG_HOME", str(home / ".config"))
        tools.disable_analytics()
        cfg = json.loads((home / ".config" / "rerun" / "analytics.json").read_text())
        assert cfg["analytics_enabled"] is False
        yield home


def _scenario() -> sc.Scenario:
    # loss with bursts exercises the Gilbert-Elliott replay; the start box is wider than the radio range
    return sc.load("ch4-flock-30").replace(run={"robots": N, "duration_s": DURATION_S}, radio={"loss": 0.2, "burst_len": 2.0})


@pytest.fixture(scope="module")
def run(tmp_path_factory, private_home):
    s = _scenario()
    d = tmp_path_factory.mktemp("run")
    sink = recorder.RerunSink(s, rrd_path=d / "recording.rrd", info={"transport": "inproc", "clock": "lockstep"}, finalize=False)
    checks, mismatches, ticks = [], [], []

    def on_tick(k, msgs):
        ticks.append(list(msgs))
        before = sink.link_totals
        for st in msgs:
            if isinstance(st, m.RadioStats):
                checks.append(st.robot_id)
                want = (st.heard, st.delivered, st.dropped_range, st.dropped_loss)
                if tuple(before[st.robot_id]) != want:
                    mismatches.append((k, st.robot_id, tuple(before[st.robot_id]), want))
        sink.observe(k, msgs)

    rec, wall = inproc.run(s, s.run.seed, on_tick=on_tick)
    sink.observe(s.ticks - 1, [st for st in rec.stats.values() if st.tick < 0])  # the nodes' final counters
    sink.close(wall)
    shutil.copy(d / "recording.rrd", d / "raw.rrd")  # as streamed: no footer, chunks in time order
    assert tools.finalize(d / "recording.rrd")  # what close() does by default
    summ = report.summary(rec, transport="inproc", clock="lockstep", seed=s.run.seed, wall_s=wall)
    report.write_json(summ, d / "summary.json")
    final = [st for st in rec.stats.values() if st.tick < 0]
    return SimpleNamespace(
        s=s,
        rec=rec,
        dir=d,
        path=d / "recording.rrd",
        raw=d / "raw.rrd",
        checks=checks,
        mismatches=mismatches,
        ticks=ticks,
        final=final,
    )


def _inventory(path: Path) -> dict[str, SimpleNamespace]:
    from rerun.chunk import RrdReader

    out: dict[str, SimpleNamespace] = collections.defaultdict(
        lambda: SimpleNamespace(static=0, rows=0, timelines=set(), columns=set(), batches=[])
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        chunks = RrdReader(path).stream().to_chunks()
    for ch in chunks:
        e = out[ch.entity_path]
        rb = ch.to_record_batch()
        e.columns |= set(rb.schema.names)
        if ch.is_static:
            e.static += ch.num_rows
        else:
            e.rows += ch.num_rows
            e.timelines |= set(ch.timeline_names)
            e.batches.append(rb)
    return out


def _values(e: SimpleNamespace, column: str) -> list:
    return [v for rb in e.batches if column in rb.schema.names for v in rb.column(column).to_pylist() if v is not None]


def test_entities_timeline_and_sample_counts(run):
    inv = _inventory(run.path)
    s, T = run.s, run.s.ticks
    radio_every = round(s.radio.period_s / s.run.tick_s)
    for i in range(N):
        assert inv[f"/robots/{i}"].static == 1
    for ent in ("/scenario", "/run", "/record/initial", "/record/end", "/arena/target/path", "/arena/start_box"):
        assert inv[ent].static >= 1, ent
    # every temporal entity is on the one sim_time timeline, a duration
    for ent, e in inv.items():
        if e.rows:
            assert e.timelines == {"sim_time"}, ent
            for rb in e.batches:
                assert str(rb.schema.field("sim_time").type) == "duration[ns]"
    robots = inv["/arena/robots"]
    assert robots.rows == T + 1  # t = 0 and every tick
    import pyarrow as pa

    t_ns = np.sort(np.concatenate([rb.column("sim_time").cast(pa.int64()).to_numpy() for rb in robots.batches]))
    assert np.allclose(t_ns * 1e-9, np.arange(T + 1) * s.run.tick_s, rtol=0, atol=1e-9)
    assert all(len(v) == N for v in _values(robots, "LineStrips2D:strips"))
    assert all(len(v) == N for v in _values(robots, "Points2D:positions"))
    assert inv["/arena/target"].rows == T + 1
    assert inv["/arena/simulators"].rows == T + 1
    assert inv["/arena/velocity"].rows == T + 1
    assert inv["/arena/links"].rows == T // radio_every
    assert {"LineStrips2D:strips", "src", "dst", "tick"} <= inv["/arena/links"].columns
    assert inv["/per_robot/tracking_error_m"].rows == T
    assert all(len(v) == N for v in _values(inv["/per_robot/tracking_error_m"], "Scalars:scalars"))
    for ent in ("/per_robot/v_mps", "/per_robot/w_rps", "/per_robot/sigma_hat"):
        assert all(len(v) == 2 * N for v in _values(inv[ent], "Scalars:scalars")), ent
    assert inv["/fleet/min_distance_m"].rows == T
    assert inv["/fleet/components"].rows == T // radio_every
    assert inv["/network/totals"].rows >= 1 and inv["/network/latency_ms"].rows >= 1
    assert len(_values(inv["/record/messages"], "Truth")) == T
    from rerun.chunk import RrdReader

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        reader = RrdReader(run.path)
        assert len(reader.blueprints()) == 1 and len(reader.recordings()) == 1
        static_names = [
            v
            for ch in reader.stream().filter(content="/per_robot/v_mps", is_static=True).to_chunks()
            for v in ch.to_record_batch().column("SeriesLines:names").to_pylist()
            if v
        ]
    assert static_names[-1] == [f"v robot {i}" for i in range(N)] + [f"v_c robot {i}" for i in range(N)]


@pytest.mark.parametrize("which", ["finalized", "raw"])
def test_readback_rebuilds_the_record_exactly(run, which):
    r = readback.read(run.path if which == "finalized" else run.raw)
    assert r.closed and r.complete and not r.repaired and r.last_tick == run.s.ticks
    assert r.record.s == run.s and r.seed == run.s.run.seed and not r.skipped_types
    for name in ("truth", "sim", "cmd", "est", "target"):
        assert np.array_equal(getattr(r.record, name), getattr(run.rec, name), equal_nan=True), name
    assert r.record.stats == run.rec.stats
    a, b = metrics.compute(run.rec), metrics.compute(r.record)
    assert a.keys() == b.keys()
    for k in a:
        same = (isinstance(a[k], float) and math.isnan(a[k]) and math.isnan(b[k])) or a[k] == b[k]
        assert same, (k, a[k], b[k])
    assert b["trajectory_sha256"] == run.rec.sha256()


def test_link_replay_follows_listening_areas_and_live_range_changes(tmp_path, private_home):
    """2 m cells, crossed all the time, and the radio range raised then lowered mid-run: the
    replayed counters are still every robot's own (fleet.sim.cells areas replayed exactly)."""
    s = _scenario().replace(run={"robots": 8, "duration_s": 8.0}, radio={"cell_m": 2.0, "cell_margin_m": 0.5})
    inject = {40: [m.Impair(range_m=12.0)], 100: [m.Impair(range_m=6.0)]}
    sink = recorder.RerunSink(s, rrd_path=tmp_path / "recording.rrd", info={"transport": "inproc", "clock": "lockstep"})
    checks, mismatches = 0, []

    def on_tick(k, msgs):
        nonlocal checks
        before = sink.link_totals
        for st in msgs:
            if isinstance(st, m.RadioStats):
                checks += 1
                want = (st.heard, st.delivered, st.dropped_range, st.dropped_loss)
                if tuple(before[st.robot_id]) != want:
                    mismatches.append((k, st.robot_id, tuple(before[st.robot_id]), want))
        sink.observe(k, list(msgs) + inject.get(k + 1, []))  # injected at k + 1: as if sent during k

    _, wall = inproc.run(s, s.run.seed, on_tick=on_tick, inject=inject)
    sink.close(wall)
    assert checks >= 8 * 7 and mismatches == []
    assert sink.link_totals[:, 0].sum() < 7 * sink.link_totals[:, 0].size * s.ticks // 2  # cells hid most states


def test_link_replay_matches_the_robots_radio_counters(run):
    assert len(run.checks) >= N * 3  # stats every second from every robot
    assert run.mismatches == []
    r = readback.read(run.path)
    delivered = sum(len(v) for v in r.links.values())
    assert delivered > 0 and any(len(v) < N * (N - 1) for v in r.links.values())


def test_metrics_command_matches_the_summary(run, tmp_path, capsys):
    out = tmp_path / "again.json"
    assert cli.main(["metrics", str(run.path), "--compare", str(run.dir / "summary.json"), "--summary-json", str(out)]) == 0
    again, ref = json.loads(out.read_text()), json.loads((run.dir / "summary.json").read_text())
    for k in metrics.compute(run.rec):
        assert again[k] == ref[k], k
    assert "metrics match" in capsys.readouterr().err


def test_plot_writes_pngs(run, tmp_path, capsys):
    assert cli.main(["plot", str(run.dir), "--out", str(tmp_path), "--times", "0,2,4"]) == 0
    names = {p.name for p in tmp_path.iterdir()}
    assert {"trajectories.png", "velocities.png", "snapshots.png", "distances.png", "tracking_error.png"} <= names
    for p in tmp_path.iterdir():
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_viewer_without_display_fails_in_one_line(run, tmp_path, monkeypatch, capsys):
    for var in ("DISPLAY", "WAYLAND_DISPLAY", "WAYLAND_SOCKET"):
        monkeypatch.delenv(var, raising=False)
    assert cli.main(["review", str(run.dir)]) == 1
    cap = capsys.readouterr()
    assert "trajectory_sha256" in cap.out and len(cap.err.strip().splitlines()) == 1 and "display" in cap.err
    out = tmp_path / "viewer-run"
    code = cli.main(["run", "--transport", "inproc", "--robots", "2", "--duration-s", "1", "--viewer", "--out", str(out)])
    cap = capsys.readouterr()
    assert code == 2 and len(cap.err.strip().splitlines()) == 1 and "display" in cap.err and "Traceback" not in cap.err
    assert not out.exists()
    assert cli.main(["metrics", str(tmp_path / "missing.rrd")]) == 2


def test_cut_recording_is_repaired_and_read_up_to_its_last_tick(run, tmp_path):
    data = run.raw.read_bytes()
    cut = tmp_path / "cut.rrd"
    cut.write_bytes(data[: len(data) // 2])
    r = readback.read(cut)
    assert r.repaired and not r.closed and not r.complete
    L = r.last_tick
    assert 0 < L < run.s.ticks
    assert np.array_equal(r.record.truth[: L + 1], run.rec.truth[: L + 1])
    assert r.trimmed().truth.shape[0] == L + 1


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGKILL], ids=["sigint", "crash"])
def test_interrupted_run_leaves_a_readable_recording(sig, tmp_path, private_home):
    out = tmp_path / "run"
    rrd = out / "recording.rrd"
    env = dict(os.environ, HOME=str(private_home), XDG_CONFIG_HOME=str(private_home / ".config"))
    cmd = [
        sys.executable,
        str(ROOT / "launch.py"),
        "--transport",
        "inproc",
        "--robots",
        "4",
        "--duration-s",
        "600",
        "--out",
        str(out),
    ]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=tmp_path)
    try:
        deadline = time.monotonic() + 180  # a guard against a hung child, not a timing assertion
        # past the static part (its first flush), then grown again: ticks are on disk
        first = 0
        while not (first and rrd.stat().st_size > first + 50_000):
            if not first and rrd.exists() and rrd.stat().st_size > 150_000:
                first = rrd.stat().st_size
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "the run never wrote its recording"
            time.sleep(0.05)
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    if sig == signal.SIGINT:
        assert proc.returncode == 130 and "interrupted" in err and "Traceback" not in err
    r = readback.read(rrd)
    assert r.closed == (sig == signal.SIGINT) and not r.complete
    L = r.last_tick
    assert L >= 1
    base = sc.load("ch4-flock-30")
    s = base.replace(run={"robots": 4, "duration_s": L * base.run.tick_s})
    ref, _ = inproc.run(s, s.run.seed)
    assert np.array_equal(r.record.truth[: L + 1], ref.truth)
    shutil.rmtree(out, ignore_errors=True)


def test_streaming_to_a_running_server(run, tmp_path, private_home):
    """--rerun-url: a Rerun server (bound to 127.0.0.1, saving what it receives) gets the whole run."""
    port = tools.free_port()
    saved = tmp_path / "server.rrd"
    env = tools.cli_env() | {"HOME": str(private_home), "XDG_CONFIG_HOME": str(private_home / ".config")}
    server = subprocess.Popen(
        [*tools.rerun_cli(), "--bind", "127.0.0.1", "--port", str(port), "--save", str(saved)],
        env=env,
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.monotonic() + 60  # guards against a hung server only
        while not tools.reachable("127.0.0.1", port, 0.2):
            assert server.poll() is None and time.monotonic() < deadline, "the Rerun server did not start"
            time.sleep(0.1)
        sink = recorder.RerunSink(run.s, url=f"rerun+http://127.0.0.1:{port}/proxy")
        for k, msgs in enumerate(run.ticks):
            sink.observe(k, msgs)
        sink.observe(run.s.ticks - 1, run.final)
        sink.close()
        r = None
        while r is None or not r.closed:
            assert time.monotonic() < deadline, "the server never saved the end of the run"
            time.sleep(0.2)
            try:
                r = readback.read(saved)
            except readback.ReadbackError:
                r = None
    finally:
        server.terminate()
        try:
            server.wait(timeout=30)
        except subprocess.TimeoutExpired:
            server.kill()
            server.wait()
    assert r.complete and r.record.sha256() == run.rec.sha256() and r.record.stats == run.rec.stats


def test_a_recorder_behind_its_run_logs_the_data_undrawn_and_readback_is_unchanged(run, tmp_path):
    """Far behind in a realtime run the recorder logs each tick's data and events but skips
    the views: the recording then reads back to the same run bit for bit, with no drawing."""
    sink = recorder.RerunSink(run.s, rrd_path=tmp_path / "recording.rrd", info={"transport": "inproc", "clock": "realtime"})
    for k, msgs in enumerate(run.ticks):
        sink.observe(k, msgs, draw=k < 20)  # it falls behind after tick 20
    sink.observe(run.s.ticks - 1, run.final, draw=False)
    sink.close()
    assert sink.ticks_undrawn == len(run.ticks) + 1 - 20
    r = readback.read(tmp_path / "recording.rrd")
    assert r.complete and r.record.sha256() == run.rec.sha256()
    inv, full = _inventory(tmp_path / "recording.rrd"), _inventory(run.path)
    drawn = [e for e in full if e.lstrip("/").startswith(("arena/", "per_robot/", "fleet/"))]
    assert drawn and all(inv[e].rows < full[e].rows for e in drawn if full[e].rows > 20)
