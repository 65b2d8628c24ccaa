"""The multi-process runtime tested as processes: launch, signal, check exit codes, summaries,
equivalence with the in-process runner, and that no child process survives."""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pins
import pytest
from procs import LAUNCH, TICK_S, LauncherProcess, client_of, inproc_record, samples
from procs import inproc_sha as _inproc_sha
from procs import running as _running

from fleet.analysis import metrics
from fleet.runtime import control
from fleet.runtime import transport as tr
from fleet.wire import keys
from fleet.wire import messages as m

pytestmark = pytest.mark.slow

FLEET = [sys.executable, "-c", "import sys; from fleet.cli import main; sys.exit(main(sys.argv[1:]))"]


class Launched(LauncherProcess):
    """A launcher subprocess writing into ``tmp/run``; stdout and stderr go to files."""

    def __init__(self, tmp: Path, args: list[str], env: dict[str, str] | None = None, wrap: tuple[str, ...] = ()):
        """``wrap``: a command that runs the launcher (``timeout 120``), in a session of its own."""
        self.dir = tmp / "run"
        self.summary_path = tmp / "summary.json"
        self.out_path, self.err_path = tmp / "launcher.out", tmp / "launcher.err"
        cmd = [*wrap, *LAUNCH, *args, "--out", str(self.dir), "--summary-json", str(self.summary_path)]
        self.wrapped = bool(wrap)
        with open(self.out_path, "w") as out, open(self.err_path, "w") as err:
            self.proc = subprocess.Popen(
                cmd, stdout=out, stderr=err, cwd=tmp, env={**os.environ, **(env or {})}, start_new_session=self.wrapped
            )
        self._pids: dict[str, int] = {}

    def info(self, timeout_s: float = 60.0) -> dict[str, Any]:
        """run.json once the router is open (children have their PIDs by then)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            try:
                info = json.loads((self.dir / "run.json").read_text())
                if info.get("router_open"):
                    self._pids = info["children"]
                    return info
            except (OSError, ValueError):
                pass
            assert self.proc.poll() is None, f"launcher exited early: {self.err()}"
            time.sleep(0.05)
        raise AssertionError("the launcher did not open its router in time")

    def child_pids(self) -> dict[str, int]:
        if not self._pids:
            self.info()
        return self._pids

    def summary(self) -> dict[str, Any]:
        return json.loads(self.summary_path.read_text())

    def cleanup(self) -> None:
        if self.wrapped:  # the wrapper and the launcher under it
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self.proc.pid, signal.SIGKILL)
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()
        for pid in self._pids.values():
            if _running(pid):
                os.kill(pid, signal.SIGKILL)


@contextmanager
def launched(tmp: Path, *args: str, env: dict[str, str] | None = None, wrap: tuple[str, ...] = ()) -> Iterator[Launched]:
    run = Launched(tmp, list(args), env, wrap)
    try:
        yield run
    finally:
        run.cleanup()


@contextmanager
def _clock_held(run: Launched, robot: str = "robot/0", timeout_s: float = 60.0) -> Iterator[None]:
    """Hold a lockstep run at its first tick while the body runs (a tool's requests, say):
    ``robot``, once up (its log's "ready" line: subscribed, its token declared), is stopped
    with SIGSTOP, so the clock waits for its ``Done`` of tick 0, and continued after. What the
    body sends reaches the launcher before the ticks it is for, however fast the machine runs
    the fleet (the body must end within the run's ``hang_timeout_s``, 10 s, or the clock goes
    on without the robot)."""
    pid = run.child_pids()[robot]
    log = run.dir / f"{robot.replace('/', '-')}.log"
    deadline = time.monotonic() + timeout_s
    while " ready after " not in (log.read_text() if log.exists() else ""):
        assert time.monotonic() < deadline and run.proc.poll() is None, f"{robot} did not get ready: {run.err()}"
        time.sleep(0.02)
    os.kill(pid, signal.SIGSTOP)
    try:
        yield
    finally:
        os.kill(pid, signal.SIGCONT)


def _gone(pids: dict[str, int], timeout_s: float = 10.0) -> list[str]:
    """Names of the processes still running after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while True:
        alive = [n for n, p in pids.items() if _running(p)]
        if not alive or time.monotonic() >= deadline:
            return alive
        time.sleep(0.05)


def _wait_tick(run: Launched, k: int, timeout_s: float = 120.0) -> int:
    """Listen to the run until a tick >= k (or the start message) goes by. A robot's truth of
    tick >= k counts too: the realtime clock's one start message may go by before this
    client has subscribed."""
    from fleet.wire.runtime import Tick

    info = run.info()
    with tr.open_session(client_of(run.dir)) as session:
        bus = tr.Bus(session, info["run"])
        bus.subscribe(keys.CLOCK_TICK)
        bus.subscribe(keys.ROBOT_TRUTH)
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for item in bus.poll(0.1):
                msg = item.msg
                if isinstance(msg, Tick) and (msg.tick >= k or msg.epoch_s > 0) or isinstance(msg, m.Truth) and msg.tick >= k:
                    return msg.tick
    raise AssertionError(f"tick {k} never came")


# ----------------------------------------------------------------------------- lockstep == in-process


def test_lockstep_equals_inproc_with_loss_and_latency(tmp_path):
    """Acceptance: ch4-flock, 10 robots, 20 s, 20 % loss, 50 ms latency: the same trajectory."""
    args = ["ch4-flock-30", "--robots", "10", "--duration-s", "20", "--loss", "0.2", "--latency-ms", "50", "--no-record"]
    with launched(tmp_path, *args) as run:
        pids = run.child_pids()
        assert run.wait() == 0, run.err()
        summ = run.summary()
        assert _gone(pids, 0.0) == []  # reaped before the launcher exited
    rec = inproc_record(10, 20.0, loss=0.2, latency_ms=50.0)
    assert summ["trajectory_sha256"] == rec.sha256()
    # and the same as before the code moved into layers
    assert pins.differences("ch4-flock-30/0/10-robots-20s-lossy", samples(rec, pins.EVERY_S)) == []
    assert summ["transport"] == "zenoh" and summ["clock"] == "lockstep"
    assert summ["ticks_completed"] == round(20.0 / TICK_S) and summ["interrupted"] is False
    assert summ["robots_crashed"] == 0 and summ["malformed_dropped"] == 0
    assert summ["processes"] == 12 and summ["radio_dropped_loss"] > 0
    assert "trajectory_sha256" in run.out()
    logs = sorted(p.name for p in run.dir.glob("*.log"))
    assert logs == sorted(["target.log", "positioning.log"] + [f"robot-{i}.log" for i in range(10)])


def test_thirty_robot_processes_run_ch4_flock_30_like_the_in_process_run(tmp_path):
    """The full fleet (30 robots, seed 0) as 32 node processes, lockstep, for its first 20 s: the
    in-process trajectory bit for bit (its whole 60 s meets the acceptance in
    tests/test_claims.py, where the in-process run of seed 0 is pinned too)."""
    want = _inproc_sha(30, 20.0)
    with launched(tmp_path, "ch4-flock-30", "--duration-s", "20", "--no-record") as run:
        assert run.wait(600) == 0, run.err()
        summ = run.summary()
    assert summ["processes"] == 32 and summ["ticks_completed"] == round(20.0 / TICK_S) and summ["robots_crashed"] == 0
    assert summ["trajectory_sha256"] == want
    assert summ["collisions_robot_robot"] == 0 and summ["collisions_robot_target"] == 0


def test_live_impair_applies_at_its_tick_like_inproc_inject(tmp_path):
    imp = m.Impair(loss=0.5, latency_ms=100.0)
    with launched(tmp_path, "--robots", "5", "--duration-s", "10", "--no-record") as run:
        with _clock_held(run):
            control.send(imp, run_dir=run.dir, connect=None, run=None, at_s=2.0)  # as the run's tool
        assert run.wait() == 0, run.err()
        summ = run.summary()
    assert summ["live_changes"] == 1
    k = int(summ["live_change_ticks"])
    assert k == round(2.0 / TICK_S)  # asked before tick 0 (the nodes were still starting): exactly at 2 s
    assert summ["trajectory_sha256"] == _inproc_sha(5, 10.0, inject={k: [imp]})
    assert summ["trajectory_sha256"] != _inproc_sha(5, 10.0)


def test_a_live_range_of_every_cell_and_back_keeps_the_run_equal_to_inproc(tmp_path):
    """``fleet impair --range-m 1e6`` (a range of 10^5 cells: every robot listens to every
    cell, one subscriber) and back to the scenario's range: no robot builds the cells, none
    misses a state while its subscriptions swap (a lockstep tick would wait for it), none
    hears one twice; the same trajectory as in process."""
    from fleet import scenario as sc

    back = sc.load("ch4-flock-30").radio.range_m
    changes = ((m.Impair(range_m=1e6), 1.0), (m.Impair(range_m=back), 2.5))
    with launched(tmp_path, "--robots", "5", "--duration-s", "4", "--no-record") as run:
        with _clock_held(run):
            for imp, at in changes:
                control.send(imp, run_dir=run.dir, connect=None, run=None, at_s=at)
        assert run.wait() == 0, run.err()
        summ = run.summary()
    assert summ["live_changes"] == 2 and summ["robots_alive_at_end"] == 5
    ks = [int(k) for k in summ["live_change_ticks"].split(",")]
    assert ks == [round(at / TICK_S) for _, at in changes]
    rec = inproc_record(5, 4.0, inject={k: [imp] for k, (imp, _) in zip(ks, changes)})
    assert summ["trajectory_sha256"] == rec.sha256()
    want = metrics.compute(rec)
    for key in ("radio_heard", "radio_delivered", "radio_dropped_range"):  # each state heard once
        assert summ[key] == want[key], key


def test_live_faults_act_on_the_processes_like_the_same_faults_on_a_schedule(tmp_path):
    """`fleet fault kill:robot-1 --at-s 1` then `restart:robot-1 --at-s 2` to a live lockstep
    run: a SIGKILL, then a fresh process, and the trajectory of the same schedule in process."""
    from fleet import cli
    from fleet import scenario as sc
    from fleet.runtime import inproc
    from fleet.scenario import faults

    with launched(tmp_path, "--robots", "4", "--duration-s", "4", "--no-record") as run:
        with _clock_held(run):
            for spec, at in (("kill:robot-1", "1"), ("restart:robot-1", "2")):
                assert cli.main(["fault", spec, "--at-s", at, "--run-dir", str(run.dir)]) == 0
        assert run.wait() == 0, run.err()
        summ = run.summary()
        log = run.err()
    assert "robot/1 died (killed by the fault schedule at tick 20, exit code -9)" in log
    assert "robot/1 restarted for tick 40: a fresh process" in log and summ["processes_restarted"] == 1
    s = sc.load("ch4-flock-30").replace(run={"robots": 4, "duration_s": 4.0})
    s = s.replace(faults=[sc.to_dict(faults.parse(x)) for x in ("kill:robot-1@1s", "restart:robot-1@2s")])
    assert summ["trajectory_sha256"] == inproc.run(s, 0)[0].sha256()


def test_exec_spawned_children_give_the_same_run(tmp_path):
    with launched(tmp_path, "--robots", "2", "--duration-s", "2", "--no-record", env={"FLEET_SPAWN": "exec"}) as run:
        pids = run.child_pids()
        assert run.wait() == 0, run.err()
        summ = run.summary()
        assert _gone(pids, 0.0) == []
    assert summ["trajectory_sha256"] == _inproc_sha(2, 2.0)


# ----------------------------------------------------------------------------- hygiene


def test_sigint_stops_everything_and_still_summarises(tmp_path):
    with launched(tmp_path, "--robots", "4", "--duration-s", "120", "--no-record") as run:
        run.info()
        pids = run.child_pids()
        _wait_tick(run, 30)
        # a node runs Zenoh on one worker thread (process.NODE_ZENOH_RUNTIME): 5 threads, not 9
        if "ZENOH_RUNTIME" not in os.environ:  # a user's own setting wins
            assert len(os.listdir(f"/proc/{pids['robot/0']}/task")) <= 6
        run.proc.send_signal(signal.SIGINT)
        assert run.wait(60) == 0, run.err()
        summ = run.summary()
        assert _gone(pids, 0.0) == []
    k = summ["ticks_completed"]
    assert summ["interrupted"] is True and 30 <= k < round(120.0 / TICK_S)
    assert summ["duration_s"] == pytest.approx(k * TICK_S)
    # the ticks that were run are the in-process run of that length
    assert summ["trajectory_sha256"] == _inproc_sha(4, k * TICK_S)
    assert "trajectory_sha256" in run.out()


def test_sigterm_in_realtime_stops_everything(tmp_path):
    with launched(tmp_path, "--robots", "3", "--duration-s", "60", "--clock", "realtime", "--no-record") as run:
        run.info()
        pids = run.child_pids()
        _wait_tick(run, 0)
        time.sleep(1.0)
        run.proc.send_signal(signal.SIGTERM)
        assert run.wait(60) == 0, run.err()
        summ = run.summary()
        assert _gone(pids, 0.0) == []
    assert summ["clock"] == "realtime" and summ["interrupted"] is True
    assert 0 < summ["ticks_completed"] < round(60.0 / TICK_S)
    for key in (
        "deadline_misses",
        "deadline_miss_rate",
        "max_lateness_ms",
        "real_time_factor",
        "rate",
        "cpu_s_robot_mean",
        "rss_mb_robot_mean",
    ):
        assert key in summ


def test_a_signal_delivered_twice_at_once_is_one_request_and_a_later_one_the_second(monkeypatch):
    """``timeout(1)`` sends its signal to the launcher and again to its process group: one
    request to stop, not the second signal that kills the children; a later one still is."""
    import types

    from fleet.runtime import children as ch

    now = [100.0]
    monkeypatch.setattr(ch, "time", types.SimpleNamespace(monotonic=lambda: now[0]))
    killed: list[Any] = []
    monkeypatch.setattr(ch, "kill_now", killed.append)
    sig = ch.Signals(lambda: ["a child"])
    sig._on_signal(signal.SIGTERM, None)
    now[0] += 0.001
    sig._on_signal(signal.SIGTERM, None)
    assert sig.interrupted and sig.count == 1 and killed == []
    now[0] += ch.SAME_SIGNAL_S
    sig._on_signal(signal.SIGINT, None)
    assert sig.count == 2 and killed == [["a child"]]


@pytest.mark.skipif(shutil.which("timeout") is None, reason="no timeout(1) here")
def test_a_run_under_timeout_stops_gracefully_when_timeout_is_interrupted(tmp_path):
    """``timeout 120 python launch.py ...`` and SIGINT to ``timeout``: it passes the signal
    to the launcher and again to its process group, the launcher's too; every node still
    stops by itself and reports, nothing is killed (before, 2 of 3 such runs had their nodes
    SIGKILLed as at a second Ctrl-C)."""
    args = ("--robots", "3", "--duration-s", "60", "--clock", "realtime", "--no-record")
    with launched(tmp_path, *args, wrap=("timeout", "120")) as run:
        run.info()
        pids = run.child_pids()
        _wait_tick(run, 0)
        run.proc.send_signal(signal.SIGINT)
        assert run.wait(60) == 0, run.err()
        summ = run.summary()
        assert _gone(pids, 0.0) == []
    assert summ["interrupted"] is True and summ["reports_missing"] == 0 and summ["robots_crashed"] == 0
    assert "died" not in run.err()


def _nice(pid: int) -> int:
    stat = Path(f"/proc/{pid}/stat").read_text()
    return int(stat[stat.rindex(")") + 2 :].split()[16])  # proc(5): field 19, nice


def test_sigkill_of_the_launcher_takes_the_children_down(tmp_path):
    """(And, while it runs: the services at the launcher's priority, the robots nicer.)"""
    from fleet.runtime.host import NODE_NICE

    with launched(tmp_path, "--robots", "3", "--duration-s", "60", "--clock", "realtime", "--no-record") as run:
        run.info()
        pids = run.child_pids()
        assert len(pids) == 5
        _wait_tick(run, 0)
        base = _nice(run.proc.pid)
        assert {name: _nice(pid) - base for name, pid in pids.items()} == {
            "positioning": 0,
            "target": 0,
            **{f"robot/{i}": NODE_NICE for i in range(3)},
        }
        run.proc.kill()
        run.proc.wait()
        assert _gone(pids) == []


# ----------------------------------------------------------------------------- faults


def test_a_robot_killed_mid_run_does_not_stop_the_others(tmp_path):
    with launched(tmp_path, "--robots", "5", "--duration-s", "20", "--no-record") as run:
        run.info()
        pids = run.child_pids()
        _wait_tick(run, 40)
        os.kill(pids["robot/2"], signal.SIGKILL)
        assert run.wait() == 0, run.err()
        summ = run.summary()
        assert _gone(pids, 0.0) == []
    assert summ["robots_crashed"] == 1 and summ["crashed_nodes"] == "robot/2"
    assert summ["ticks_completed"] == round(20.0 / TICK_S) and summ["robots_alive_at_end"] == 4
    assert "robot/2 died" in run.err()


def test_malformed_payloads_on_robot_topics_are_counted_and_dropped(tmp_path):
    """The bus's own checks (access control off: any authenticated client may put anywhere)."""
    good = m.SimState(1, 1, 0.05, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)
    with launched(tmp_path, "--robots", "4", "--duration-s", "20", "--no-record", "--no-access-control") as run:
        info = run.info()
        with tr.open_session(client_of(run.dir)) as session:
            bus = tr.Bus(session, info["run"])
            while run.proc.poll() is None:
                bus.put_raw("robot/1/sim", b"\x01\x01not a state", tr.stamp(3))
                bus.put_raw("robot/1/sim", m.encode(good))  # well formed, but no tick stamp
                bus.put_raw("robot/3/sim", m.encode(good), tr.stamp(3))  # robot 1's state on robot 3's key
                bus.put_raw("robot/1/truth", b"\x07", tr.stamp(3))
                # a tool may ask the launcher to forward control messages only, not robot data
                bus.put_raw(keys.request_topic("robot/1/sim"), m.encode(good))
                time.sleep(0.02)
        assert run.wait() == 0, run.err()
        summ = run.summary()
    assert summ["malformed_dropped"] > 0 and summ["live_changes"] == 0
    assert summ["trajectory_sha256"] == _inproc_sha(4, 20.0)


# ----------------------------------------------------------------------------- command line


def test_default_launch_smoke(tmp_path):
    """``python launch.py --robots 5 --duration-s 5``: run dir under runs/, table, exit 0."""
    r = subprocess.run(LAUNCH + ["--robots", "5", "--duration-s", "5"], cwd=tmp_path, capture_output=True, text=True, timeout=240)
    assert r.returncode == 0, r.stderr
    assert "trajectory_sha256" in r.stdout and "RTF" in r.stderr
    (run_dir,) = (tmp_path / "runs").iterdir()
    assert run_dir.name.startswith("ch4-flock-30-")
    assert (run_dir / "summary.json").exists() and (run_dir / "robot-4.log").exists()
    summ = json.loads((run_dir / "summary.json").read_text())
    assert summ["trajectory_sha256"] == _inproc_sha(5, 5.0)


def test_fleet_impair_reaches_a_live_run(tmp_path):
    with launched(tmp_path, "--robots", "2", "--duration-s", "30", "--clock", "realtime", "--no-record") as run:
        run.info()
        r = subprocess.run(
            FLEET + ["impair", "--loss", "0.4", "--range-m", "6"], cwd=tmp_path, capture_output=True, text=True, timeout=120
        )
        assert r.returncode == 2 and "no running fleet" in r.stderr  # there is no runs/ in tmp_path
        r = subprocess.run(
            FLEET + ["impair", "--run-dir", str(run.dir), "--loss", "0.4", "--range-m", "6"],
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert r.returncode == 0, r.stderr
        deadline = time.monotonic() + 30
        while "forwarded Impair" not in run.err() and time.monotonic() < deadline:
            time.sleep(0.1)
        run.proc.send_signal(signal.SIGINT)
        assert run.wait(60) == 0
        summ = run.summary()
    assert summ["live_changes"] == 1


@pytest.mark.parametrize(
    "argv, words",
    [
        (["impair"], "nothing to change"),
        (["impair", "--loss", "1.5"], "--loss"),
        (["run", "--connect", "tcp/127.0.0.1:7447"], "--connect needs --robot-ids"),
        (["run", "--rate", "0", "--clock", "realtime"], "--rate"),
        (["run", "--no-record", "--out", "/proc/no-such-dir/run"], "cannot create the run directory"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(tmp_path, argv, words):
    r = subprocess.run(FLEET + argv, cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and words in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr


def test_an_overloaded_realtime_run_is_summarised_complete(tmp_path):
    """Realtime at 20x the wall clock, more than 2 cores can hold: every tick still runs
    (late ones back to back), and the summary, nodes.json and the recording hold all of them."""
    from fleet.recording import readback
    from fleet.runtime.collector import overload

    with launched(tmp_path, "--robots", "6", "--duration-s", "20", "--clock", "realtime", "--rate", "20") as run:
        assert run.wait(600) == 0, run.err()[-3000:]
        summ = run.summary()
    ticks = round(20 / TICK_S)
    assert summ["ticks_completed"] == ticks and summ["duration_s"] == 20.0
    # (on 2 cores it misses most deadlines; the assertions hold however fast the machine is)
    nodes_json = json.loads((run.dir / "nodes.json").read_text())
    assert all(rep.get("ticks", 0) >= 1 for name, rep in nodes_json.items() if name != "recorder"), nodes_json
    assert all(rep["ticks"] == ticks for name, rep in nodes_json.items() if name.startswith("robot/"))
    rec = readback.read(run.dir / "recording.rrd")
    assert rec.complete and rec.last_tick == ticks
    # the verdict follows from the summary's own numbers (whether this machine kept up or not)
    assert summ["reports_missing"] == 0 and summ["truth_lag_max_s"] >= 0.0
    assert summ["overload"] == "; ".join(
        overload(summ["vehicle_deadline_miss_rate"], summ["service_deadline_miss_rate"], summ["truth_lag_max_s"], 0)
    )


def test_sigterm_stops_a_realtime_run_far_behind_its_clock(tmp_path):
    """At 1000x the wall clock the clock's tick is soon past the run's end; a stop must still
    name a tick the nodes accept (where the fleet is), and everything stops early."""
    with launched(
        tmp_path, "--robots", "4", "--duration-s", "3600", "--clock", "realtime", "--rate", "1000", "--no-record"
    ) as run:
        run.info()
        pids = run.child_pids()
        _wait_tick(run, 20)  # the clock's tick is past the end at once; the fleet is near the start
        run.proc.send_signal(signal.SIGTERM)
        assert run.wait(120) == 0, run.err()[-3000:]
        summ = run.summary()
        assert _gone(pids, 0.0) == []
    assert summ["interrupted"] is True
    assert summ["ticks_completed"] < round(3600.0 / TICK_S)


def test_a_signal_while_the_summary_is_made_does_not_lose_it(tmp_path):
    """SIGTERM after the last tick, while the launcher collects and summarises: exit 0, a summary."""
    with launched(tmp_path, "--robots", "3", "--duration-s", "10", "--clock", "realtime", "--rate", "1000", "--no-record") as run:
        deadline = time.monotonic() + 300
        while "10.00/10 s" not in run.err() and run.proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
        run.proc.send_signal(signal.SIGTERM)
        assert run.wait(120) == 0, run.err()[-3000:]
        summ = run.summary()
    assert summ["ticks_completed"] == round(10.0 / TICK_S)


def test_a_child_still_working_at_the_end_is_waited_for_and_an_idle_one_is_not(tmp_path):
    """End of a run: a child past its exit timeout that still uses CPU (a recorder catching
    up) gets more time and exits by itself; one that is idle (hung) gets SIGTERM."""
    from fleet.runtime.children import Child, stop_children

    def child(name: str, code: str) -> Child:
        c = Child("k", 0, 0, name, tmp_path / f"{name}.log", exit_timeout_s=1.0)
        c.popen = subprocess.Popen([sys.executable, "-c", code])
        return c

    busy = child("busy", "import time\nwhile time.process_time() < 1.5: pass")  # 1.5 CPU s: past its 1 s timeout
    idle = child("idle", "import time\ntime.sleep(60)")
    try:
        t0 = time.monotonic()
        stop_children([busy, idle])
        took = time.monotonic() - t0
    finally:
        for c in (busy, idle):
            if c.popen.poll() is None:
                c.popen.kill()
                c.popen.wait()
    assert busy.exit_code == 0  # it finished its work: not killed
    assert idle.exit_code == -signal.SIGTERM
    assert took < 30.0


def test_forked_nodes_wait_at_the_gate_until_the_launcher_opens_it():
    """Nodes forked before the router opens wait on the launcher's gate (no zenoh.open
    retries meanwhile); opening it lets every one through, and a node forked after that
    passes at once."""
    from fleet.runtime.children import Gate

    gate = Gate()
    r, w = os.pipe()
    pids = []
    try:
        for i in range(3):
            pid = os.fork()
            if pid == 0:  # a node: wait, then say so
                try:
                    os.close(r)
                    gate.wait()
                    os.write(w, bytes([i]))
                finally:
                    os._exit(0)
            pids.append(pid)
        os.set_blocking(r, False)
        time.sleep(0.5)
        with pytest.raises(BlockingIOError):  # all three still at the gate
            os.read(r, 8)
        gate.open()
        os.set_blocking(r, True)
        got = b""
        while len(got) < 3:
            got += os.read(r, 8)
        assert sorted(got) == [0, 1, 2]
        pid = os.fork()
        if pid == 0:
            try:
                gate.wait()
                os.write(w, b"x")
            finally:
                os._exit(0)
        pids.append(pid)
        assert os.read(r, 1) == b"x"
    finally:
        for pid in pids:
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            os.waitpid(pid, 0)
        gate.close()
        os.close(r)
        os.close(w)
