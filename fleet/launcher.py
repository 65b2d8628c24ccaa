"""The launcher: every node in its own OS process over Zenoh (``python launch.py [SCENARIO]``).

One launcher process is the fabric and the conductor of a run:

* it opens the run's Zenoh **router** on ``tcp/127.0.0.1:<free port>`` (or ``--listen``) and
  writes ``run.json`` and ``scenario.json`` into the run directory;
* it starts one process per node (target, positioning, each robot, and the recorder unless
  ``--no-record``; :mod:`fleet.process`), each a client of the router, in its own process
  group, a little nicer than the launcher, logging to ``<run-dir>/<node>.log``; children
  die with it (parent-death signal). By default they are forked from the launcher *before*
  it opens any Zenoh session, with every module imported and the scenario validated, so a
  node is up in a fraction of a second and shares those pages; ``FLEET_SPAWN=exec`` starts
  fresh ``python -m fleet.process`` interpreters instead (~2 s of CPU each, mostly imports);
* with ``--robot-ids`` it starts only those robots: the others are *remote*, run by a
  connecting side on another host (:mod:`fleet.multihost`), members of the barrier that it
  waits for (liveliness) and supervises by liveliness alone; it answers the connecting
  sides' queries for the run description;
* it runs the **clock** (:mod:`fleet.clock`): the lockstep barrier, or the realtime epoch;
* it **supervises**: a node whose liveliness token vanishes or whose process exits before
  the end is dropped from the barrier and reported; the others carry on;
* it **collects** truth, telemetry, target and radio statistics into a
  :class:`fleet.record.Record` (waiting, at the end, until the nodes' totals say it has
  everything) and prints the summary; SIGINT/SIGTERM end the run early, still with a summary
  of the ticks completed, and exit 0;
* it forwards live control messages from tools (``fleet impair``) into the clock.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import re
import secrets
import signal
import subprocess
import sys
import time
import warnings
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

from fleet.cli import UsageError

log = logging.getLogger("fleet.launcher")

STARTUP_S_PER_NODE = 3.0  # allowed start-up time per node (Python + numpy + scipy imports)
COLLECT_TIMEOUT_S = 15.0  # end of run: wait this long for the nodes' last messages
EXIT_TIMEOUT_S = 5.0  # then this long for the processes to exit before SIGTERM, then SIGKILL
RECORDER_EXIT_TIMEOUT_S = 60.0  # the recorder may still be flushing its recording
STALL_S = 120.0  # lockstep: no tick completed for this long means something is wrong: stop
PROGRESS_S = 0.5
HUNG_S = 10.0  # a node whose token vanished but whose process lives on this long has crashed
CONTROL_PREFIX = "control/"  # the only topics tools may ask the launcher to publish on


def _say(text: str) -> None:
    """A line for the user on stderr (never fails: stderr may be a pipe whose reader left)."""
    try:
        print(text, file=sys.stderr, flush=True)
    except (OSError, ValueError):
        pass


# ----------------------------------------------------------------------------- children


@dataclass
class Child:
    kind: str
    index: int
    nid: int
    name: str
    log_path: Path
    popen: Any = None  # subprocess.Popen or Forked
    ready: bool = False
    finished: bool = False  # sent its final Done
    crashed: bool = False
    exit_code: int | None = None
    gone_at: float | None = None  # its liveliness token vanished
    remote: bool = False  # run by a connecting side on another host (no process here: popen is None)

    @property
    def in_barrier(self) -> bool:
        return self.kind != "recorder"

    def exited(self) -> bool:
        """Its process has exited (a remote node: its liveliness token is gone)."""
        return self.gone_at is not None if self.popen is None else self.popen.poll() is not None


def _log_name(name: str) -> str:
    return name.replace("/", "-") + ".log"


class Forked:
    """A child forked from the launcher, with the part of ``Popen``'s interface we use."""

    def __init__(self, pid: int):
        self.pid = pid
        self.returncode: int | None = None

    def poll(self) -> int | None:
        if self.returncode is None:
            try:
                pid, status = os.waitpid(self.pid, os.WNOHANG)
            except ChildProcessError:
                self.returncode = -1
                return self.returncode
            if pid != 0:
                self.returncode = os.waitstatus_to_exitcode(status)
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        deadline = None if timeout is None else time.monotonic() + timeout
        while self.poll() is None:
            if deadline is not None and time.monotonic() >= deadline:
                raise subprocess.TimeoutExpired(f"pid {self.pid}", timeout or 0.0)
            time.sleep(0.01)
        return self.returncode  # type: ignore[return-value]

    def send_signal(self, sig: int) -> None:
        if self.poll() is None:
            os.kill(self.pid, sig)

    def kill(self) -> None:
        self.send_signal(signal.SIGKILL)


def spawn(child: Child, run_dir: Path, s: Any, method: str) -> None:
    """Start a node process in its own process group, logging to its file.

    ``fork`` (default): fork the launcher, which has every module imported and the scenario
    validated, *before* it opens any Zenoh session (a fork after ``zenoh.open`` hangs);
    the child then builds its node and connects. ``exec``: a fresh interpreter
    (``python -m fleet.process``) that imports and validates everything itself, ~2 s of
    CPU per process on this machine.
    """
    if method == "exec":
        cmd = [sys.executable, "-m", "fleet.process", "--run-dir", str(run_dir), "--kind", child.kind,
               "--index", str(child.index), "--parent-pid", str(os.getpid())]
        with open(child.log_path, "ab") as logf:
            child.popen = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=logf, stderr=subprocess.STDOUT,
                                           process_group=0, close_fds=True)
        return
    from fleet import process

    sys.stdout.flush()
    sys.stderr.flush()
    parent = os.getpid()
    pid = os.fork()
    if pid == 0:  # the child: never returns
        process.run_forked(run_dir, child.kind, child.index, parent, child.log_path, s)
    child.popen = Forked(pid)  # type: ignore[assignment]


def kill_now(children: list[Child]) -> None:
    """SIGKILL every child still running (a second Ctrl-C)."""
    for c in children:
        if c.popen is not None and c.popen.poll() is None:
            c.popen.kill()


def write_run_json(run_dir: Path, info: dict[str, Any]) -> None:
    """``run_dir/run.json``, replaced atomically (tools read it while the run goes on)."""
    tmp = run_dir / "run.json.tmp"
    tmp.write_text(json.dumps(info, indent=1) + "\n")
    tmp.replace(run_dir / "run.json")


def stop_children(children: list[Child], timeout_s: float, recorder_timeout_s: float, quiet: bool = False) -> None:
    """Wait for the children to exit, then SIGTERM, then SIGKILL; reap every one."""
    def wait_all(deadline_of: Any) -> None:
        for c in children:
            if c.popen is None or c.popen.returncode is not None:
                continue
            try:
                c.popen.wait(timeout=max(0.0, deadline_of(c) - time.monotonic()))
            except subprocess.TimeoutExpired:
                pass

    t0 = time.monotonic()
    wait_all(lambda c: t0 + (recorder_timeout_s if c.kind == "recorder" else timeout_s))
    for sig, grace in ((signal.SIGTERM, 3.0), (signal.SIGKILL, 5.0)):
        alive = [c for c in children if c.popen is not None and c.popen.poll() is None]
        if not alive:
            break
        for c in alive:
            if not quiet:
                log.warning("%s did not exit; sending %s", c.name, sig.name)
            try:
                c.popen.send_signal(sig)  # type: ignore[union-attr]
            except ProcessLookupError:
                pass
        t1 = time.monotonic()
        wait_all(lambda c: t1 + grace)
    for c in children:
        if c.popen is not None:
            c.exit_code = c.popen.poll()


# ----------------------------------------------------------------------------- progress


class Progress:
    """One status line on stderr: sim time, real-time factor, live robots, messages/s
    (lockstep: published by all nodes, from the manifests; realtime: collected by the
    launcher, which is all it hears of)."""

    def __init__(self, stream: TextIO, total_s: float):
        self.stream, self.total_s = stream, total_s
        self.tty = stream.isatty()
        self.last = 0.0
        self.last_line = 0.0
        self.last_msgs = 0
        self.last_t = time.monotonic()
        self.shown = False

    def update(self, sim_s: float, wall_s: float, robots: int, of: int, msgs: int, force: bool = False) -> None:
        now = time.monotonic()
        if not force and now - self.last < PROGRESS_S:
            return
        if force:  # the last line: the average over the run
            rate = msgs / wall_s if wall_s > 0 else 0.0
        else:
            rate = (msgs - self.last_msgs) / max(now - self.last_t, 1e-9)
        self.last, self.last_t, self.last_msgs = now, now, msgs
        rtf = sim_s / wall_s if wall_s > 0 else 0.0
        line = f"t {sim_s:7.2f}/{self.total_s:g} s  RTF {rtf:5.2f}  robots {robots}/{of}  {rate:8.0f} msg/s"
        try:
            if self.tty:
                self.stream.write("\r" + line + "\x1b[K")
                self.shown = True
            elif force or now - self.last_line >= 5.0:  # a log file: a line every few seconds
                self.stream.write(line + "\n")
                self.last_line = now
            self.stream.flush()
        except (OSError, ValueError):  # stderr closed (a pipe whose reader left): run on
            self.tty, self.last_line = False, math.inf

    def close(self) -> None:
        if self.tty and self.shown:
            self.stream.write("\n")
            self.stream.flush()


# ----------------------------------------------------------------------------- the run


def _run_dir(s: Any, out: Path | None, suffix: str = "") -> Path:
    """The run directory (:func:`fleet.report.new_run_dir`), absolute; a one-line error if it
    cannot be created."""
    from fleet.report import new_run_dir

    try:
        return new_run_dir(s, out, suffix).resolve()
    except OSError as exc:
        raise UsageError(f"cannot create the run directory {exc.filename or out}: {exc.strerror}") from None


@dataclass
class _Stats:
    reports: dict[int, Any] = field(default_factory=dict)  # node id -> NodeReport
    finals: dict[int, Any] = field(default_factory=dict)  # node id -> final Done


class Launcher:
    """One run of a scenario over Zenoh; :meth:`execute` returns the exit code."""

    def __init__(self, s: Any, args: argparse.Namespace):
        from fleet import nodes
        from fleet.runtime_messages import node_id

        self.s, self.args = s, args
        self.seed = s.run.seed
        self.clock = args.clock
        self.rate = float(args.rate)
        if not args.no_record and _recorder_available():
            _check_recording(args)  # before anything is created
        self.run_dir = _run_dir(s, args.out)
        self.run_id = f"{(s.name or 'run').replace('/', '-')}-{secrets.token_hex(4)}"
        for ch in "*$#?/ @":
            self.run_id = self.run_id.replace(ch, "-")
        self.endpoints = list(args.listen) or [_free_endpoint()]
        specs = nodes.fleet_specs(s)  # remote robots too: members of the barrier, started elsewhere
        robot_ids = getattr(args, "robot_ids", None)
        self.remote_ids = [] if robot_ids is None else sorted(set(range(s.run.robots)) - set(robot_ids))
        self.wait_s = getattr(args, "wait_s", None)
        if not args.no_record and _recorder_available():
            specs = specs + [("recorder", 0)]
        elif not args.no_record:
            _say("warning: fleet.recorder is not available; running without a recording")
        self.children: list[Child] = []
        for kind, index in specs:
            nid = node_id(kind, index)
            name = "recorder" if kind == "recorder" else _node_name(kind, index)
            self.children.append(Child(kind, index, nid, name, self.run_dir / _log_name(name),
                                       remote=kind == "robot" and index in self.remote_ids))
        self.by_name = {c.name: c for c in self.children}
        self.by_nid = {c.nid: c for c in self.children}
        self.signals = 0
        self.t_launch = time.monotonic()
        self.age_at_launch = _process_age_s()  # the command line's own start-up before this
        self.t_first: float | None = None
        self.t_end: float | None = None
        self.stats = _Stats()
        self.interrupted = False
        self.stalled = False
        self.router_open = False  # tools (fleet impair) look for this in run.json
        self.cpu_first: float | None = None  # launcher CPU time at tick 0
        self.truth_tick: dict[int, int] = {}  # robot id -> newest tick of its truth heard
        self.requests: list[Any] = []  # control messages from tools, not yet given to the clock

    # -------------------------------------------------------------- files

    def write_files(self) -> None:
        from fleet import scenario as sc

        (self.run_dir / "scenario.json").write_text(json.dumps(sc.to_dict(self.s), indent=1) + "\n")
        self.write_run_json()

    def write_run_json(self) -> None:
        info = {
            "run": self.run_id, "endpoint": self.endpoints[0], "clock": self.clock, "rate": self.rate,
            "seed": self.seed, "scenario": self.s.name, "launcher_pid": os.getpid(),
            "viewer": bool(self.args.viewer), "rerun_url": self.args.rerun_url,
            "children": {c.name: c.popen.pid for c in self.children if c.popen is not None},
            "router_open": self.router_open,
            "remote_robots": self.remote_ids,
        }
        write_run_json(self.run_dir, info)

    # -------------------------------------------------------------- signals

    def _on_signal(self, signum: int, frame: Any) -> None:
        self.signals += 1
        self.interrupted = True
        if self.signals >= 2:  # impatient: kill the children now, still summarise
            kill_now(self.children)

    # -------------------------------------------------------------- main

    def execute(self) -> int:
        from fleet import keys, transport
        from fleet.record import Record
        from fleet.robot import initial_poses
        from fleet import nodes

        self.write_files()
        self.rec = Record.empty(self.s, initial_poses(self.s, self.seed), nodes.initial_inbox(self.s)[0])
        self.progress = Progress(sys.stderr, self.s.run.duration_s)
        self.collect = (keys.ROBOT_TRUTH, keys.ROBOT_TELEMETRY, keys.TARGET, keys.ROBOT_STATS, keys.RUNTIME_REPORT_ALL)
        _say(f"run {self.run_id}: {len(self.children)} processes, router {self.endpoints[0]}, "
              f"{self.clock} clock, logs in {self.run_dir}")
        method = os.environ.get("FLEET_SPAWN", "fork")
        if method not in ("fork", "exec"):
            raise UsageError(f"FLEET_SPAWN must be 'fork' or 'exec', got '{method}'")
        if method == "fork" and _zenoh_threads():  # a session is open here: a fork would hang
            _say("warning: a Zenoh session is open in this process; starting the nodes with exec")
            method = "exec"
        if method == "fork":
            _preload()
        old = {sig: signal.signal(sig, self._on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
        try:
            try:
                for c in self.children:  # before the router opens: no fork after zenoh.open
                    if self.interrupted:
                        break
                    if not c.remote:
                        spawn(c, self.run_dir, self.s, method)
                try:
                    router = transport.open_session(transport.router_config(self.endpoints), timeout_s=0.0)
                except Exception as exc:  # zenoh.ZError: e.g. the --listen address is taken
                    reason = re.sub(r" at /\S+", "", str(exc).splitlines()[0]).rstrip(".] ")
                    raise UsageError(f"cannot open the Zenoh router on {', '.join(self.endpoints)}: {reason}") from None
                with router as session:
                    self.bus = bus = transport.Bus(session, self.run_id, self.s.radio.cell_m)
                    bus.subscribe(keys.CLOCK_DONE_ALL, wake=True)
                    for pat in self.collect:
                        bus.subscribe(pat)
                    bus.accept_requests()
                    bus.watch_liveliness()
                    self.router_open = True
                    self.write_run_json()
                    from fleet import multihost

                    self.serving = multihost.serve(session, self)  # the run description, for connecting sides
                    try:
                        if self.wait_ready():
                            self.lockstep() if self.clock == "lockstep" else self.realtime()
                        else:  # stopped or failed before tick 0: let the nodes that are up finish
                            from fleet.runtime_messages import Tick

                            self.bus.publish(Tick(0, True, 0.0, self.rate, ()))
                        self.collect_rest()
                    finally:
                        stop_children(self.children, EXIT_TIMEOUT_S, RECORDER_EXIT_TIMEOUT_S)
                        self.progress.close()
            finally:
                stop_children(self.children, 0.0, 0.0, quiet=True)  # only if the router never opened
        finally:
            for sig, h in old.items():
                signal.signal(sig, h)
        return self.summarise()

    # -------------------------------------------------------------- events

    def pump(self, timeout_s: float) -> list[Any]:
        """Handle what arrived: data into the record, presence, reports; return the rest."""
        from fleet import messages as m
        from fleet.runtime_messages import Done, NodeReport
        from fleet.transport import Presence, Received, Request

        rest = []
        for item in self.bus.poll(timeout_s):
            if isinstance(item, Received):
                msg = item.msg
                if isinstance(msg, Done):
                    if msg.final:
                        self.stats.finals[msg.node] = msg
                        c = self.by_nid.get(msg.node)
                        if c is not None:
                            c.finished = True
                    rest.append(msg)
                elif isinstance(msg, NodeReport):
                    self.stats.reports[msg.node] = msg
                else:
                    if isinstance(msg, m.Truth) and msg.tick > self.truth_tick.get(msg.robot_id, 0):
                        self.truth_tick[msg.robot_id] = msg.tick
                    self.rec.observe([msg])
            elif isinstance(item, Presence):
                c = self.by_name.get(item.name)
                if c is None:
                    continue
                if item.alive:
                    c.ready = True
                elif not c.finished and not c.crashed and c.gone_at is None:
                    # the token may overtake the node's final Done: supervise() decides later
                    # whether it crashed; the barrier stops waiting for it now
                    c.gone_at = time.monotonic()
                    rest.append(c)
            elif isinstance(item, Request):
                if item.topic.startswith(CONTROL_PREFIX):
                    self.requests.append(item)  # kept until a clock takes them (even before tick 0)
                else:  # tools may change the radio or the cameras, not speak for a node
                    self.bus.drop("request for a non-control topic", item.topic)
        return rest

    def crash(self, c: Child, why: str) -> None:
        c.crashed = True
        rc = c.popen.poll() if c.popen is not None else None
        _say(f"\n{c.name} died ({why}{'' if rc is None else f', exit code {rc}'}); the others carry on")

    def supervise(self) -> list[Child]:
        """Children that died before their final Done (newly crashed): the process exited
        with an error code, or its liveliness token vanished and the process hangs on.

        A node exits with 0 only after its final Done, which may still be queued here (or
        overtaken by the token's disappearance): that is a finished node, not a crash.
        A remote node has no process here: its token gone without a final Done has crashed."""
        from fleet.multihost import REMOTE_GONE_S

        out = []
        now = time.monotonic()
        for c in self.children:
            if c.remote and not c.crashed and not c.finished and c.gone_at is not None and now - c.gone_at > REMOTE_GONE_S:
                self.crash(c, "its liveliness token vanished; it runs on another host")
                out.append(c)
            if c.popen is None or c.crashed or c.finished:
                continue
            rc = c.popen.poll()
            if rc is not None and rc != 0:
                self.crash(c, "process exited")
                out.append(c)
            elif rc is None and c.gone_at is not None and now - c.gone_at > HUNG_S:
                self.crash(c, "its liveliness token vanished; the process hangs")
                out.append(c)
        return out

    def wait_ready(self) -> bool:
        from fleet import multihost

        deadline = time.monotonic() + 30.0 + STARTUP_S_PER_NODE * len(self.children)
        remote_wait = multihost.REMOTE_WAIT_S if self.wait_s is None else self.wait_s
        remote_deadline = time.monotonic() + remote_wait
        if self.remote_ids:
            ids = multihost.id_ranges(self.remote_ids)
            _say(f"waiting for {len(self.remote_ids)} remote robots (ids {ids}) to connect to {', '.join(self.endpoints)} "
                 f"(there: python launch.py --connect {self.endpoints[0]} --robot-ids {ids})")
        last_check = 0.0
        while not self.interrupted:
            self.pump(0.1)
            if time.monotonic() - last_check > 0.2:
                self.supervise()
                last_check = time.monotonic()
            waiting = [c for c in self.children if not c.ready and not c.crashed]
            if not waiting:
                return True
            if all(c.remote for c in waiting) and time.monotonic() > remote_deadline:
                ids = multihost.id_ranges(c.index for c in waiting)
                _say(f"error: {len(waiting)} remote robots (ids {ids}) did not connect within {remote_wait:g} s")
                self.stalled = True
                return False
            if any(not c.remote for c in waiting) and time.monotonic() > deadline:
                _say(f"error: {len(waiting)} nodes did not start in time (e.g. {waiting[0].name}; see its log)")
                self.stalled = True
                return False
        return False

    def live_robots(self) -> int:
        return sum(1 for c in self.children if c.kind == "robot" and not c.crashed)

    # -------------------------------------------------------------- lockstep

    def publish_step(self, step: Any) -> None:
        k = step.tick.tick
        for msg in step.controls:
            self.bus.publish(msg, k - 1)
            _say(f"\nforwarded {type(msg).__name__} at tick {k}: {msg}")
        self.bus.publish(step.tick)

    def lockstep(self) -> None:
        from fleet.clock import Lockstep
        from fleet.runtime_messages import Done

        members = {c.nid for c in self.children if c.in_barrier and not c.crashed}
        ls = self.ls = Lockstep(self.s.ticks, members, self.s.run.tick_s)
        self.cpu_first = time.process_time()
        for req in self.requests:  # sent while the nodes were starting
            ls.request(req.msg, req.at_s)
        self.requests.clear()
        self.t_first = time.monotonic()
        self.publish_step(ls.start())
        last_k, last_change, last_sup = 0, time.monotonic(), 0.0
        stop_deadline = math.inf
        while not ls.finished:
            steps = []
            for item in self.pump(0.05):
                if isinstance(item, Done):
                    steps.append(ls.on_done(item))
                elif isinstance(item, Child):
                    steps.append(ls.drop(item.nid))
            for req in self.requests:
                ls.request(req.msg, req.at_s)
            self.requests.clear()
            now = time.monotonic()
            if now - last_sup > 0.2:
                steps.extend(ls.drop(c.nid) for c in self.supervise())
                last_sup = now
            if self.interrupted and not ls.stopping:
                steps.append(ls.stop())
                stop_deadline = now + 2.0
            if now > stop_deadline:
                steps.append(ls.cut())
            if ls.k != last_k:
                last_k, last_change = ls.k, now
            elif now - last_change > STALL_S:
                _say(f"\nerror: lockstep tick {ls.k} made no progress for {STALL_S:.0f} s; stopping")
                self.stalled = True
                steps.append(ls.cut())
            for step in steps:
                if step is not None:
                    if step.tick.final:
                        self.t_end = time.monotonic()
                    self.publish_step(step)
            self.progress.update(ls.completed * self.s.run.tick_s, now - self.t_first, self.live_robots(),
                                 self.s.run.robots, ls.published)
        self.progress.update(ls.completed * self.s.run.tick_s, (self.t_end or now) - self.t_first,
                             self.live_robots(), self.s.run.robots, ls.published, force=True)
        self.completed = ls.completed
        self.forwarded = ls.forwarded

    # -------------------------------------------------------------- realtime

    def realtime(self) -> None:
        from fleet.clock import Realtime
        from fleet.runtime_messages import Done, Tick

        n = len(self.children)
        epoch = time.time() + 0.2 + 0.005 * n
        rt = Realtime(epoch, self.s.run.tick_s, self.rate)
        self.cpu_first = time.process_time()
        self.bus.publish(Tick(0, False, epoch, self.rate, ()))
        self.t_first = time.monotonic() + (epoch - time.time())
        queued: list[tuple[float, Any]] = []
        self.forwarded = []
        last_tick: dict[int, int] = {}
        last_sup = 0.0
        final_sent = False
        deadline = None
        while True:
            for item in self.pump(0.05):
                if isinstance(item, Done) and item.final:
                    last_tick[item.node] = item.tick  # the ticks it ran
            queued.extend((-math.inf if r.at_s is None else r.at_s, r.msg) for r in self.requests)
            self.requests.clear()
            now = time.monotonic()
            if now - last_sup > 0.2:
                self.supervise()
                last_sup = now
            k_now = rt.tick_at(time.time())
            for q in [q for q in queued if q[0] <= max(k_now, 0) * self.s.run.tick_s + 1e-9]:
                queued.remove(q)
                self.bus.publish(q[1], -1)  # delivered at each node's next tick
                self.forwarded.append((max(k_now + 1, 0), q[1]))
                _say(f"\nforwarded {type(q[1]).__name__} at about tick {max(k_now + 1, 0)}: {q[1]}")
            barrier = [c for c in self.children if c.in_barrier and not c.crashed]
            if all(c.finished for c in barrier):
                break
            if all(c.exited() for c in barrier):  # all gone: collect_rest waits for
                break  # what is still queued
            if self.interrupted and not final_sent:
                self.bus.publish(Tick(max(k_now, 0), True, epoch, self.rate, ()))
                final_sent = True
                deadline = now + COLLECT_TIMEOUT_S
            if deadline is not None and now > deadline:
                break
            robots = [self.truth_tick.get(c.index, 0) for c in barrier if c.kind == "robot"]
            sim_s = min(robots, default=0) * self.s.run.tick_s
            self.progress.update(sim_s, time.time() - epoch, self.live_robots(), self.s.run.robots,
                                 sum(self.bus.received.values()))
        # the run lasts at least until its last tick's period is over
        self.t_end = max(time.monotonic(), self.t_first + rt.due(self.s.ticks) - epoch)
        barrier = [c for c in self.children if c.in_barrier and not c.crashed]
        self.completed = min((last_tick.get(c.nid, 0) for c in barrier), default=0)
        if self.interrupted:
            self.t_end = min(self.t_end, time.monotonic())
        self.progress.update(self.completed * self.s.run.tick_s, self.t_end - self.t_first, self.live_robots(),
                             self.s.run.robots, sum(self.bus.received.values()), force=True)

    # -------------------------------------------------------------- the end

    def complete_collection(self) -> bool:
        """Every message the finished nodes' totals promise on a collected topic is here."""
        from fleet import keys
        from fleet.runtime_messages import manifest_topic

        want: Counter[str] = Counter()
        for d in self.stats.finals.values():
            for t, r, _, n in d.counts:
                topic = manifest_topic(t, r)
                if any(keys.matches(p, topic) for p in self.collect):
                    want[topic] += n
        return all(self.bus.received[t] >= n for t, n in want.items())

    def _expected(self) -> list[Child]:
        """The nodes whose final report the summary waits for (a run stopped before tick 0
        does not wait for nodes that never came up)."""
        started = self.t_first is not None
        return [c for c in self.children if c.in_barrier and not c.crashed and (started or c.ready)]

    def collect_rest(self) -> None:
        deadline = time.monotonic() + COLLECT_TIMEOUT_S
        while time.monotonic() < deadline and self.signals < 2:
            self.pump(0.05)
            self.supervise()
            expected = self._expected()
            if all(c.finished for c in expected) and self.complete_collection() and \
                    all(c.nid in self.stats.reports for c in expected):
                return
        missing = [c.name for c in self._expected() if not c.finished]
        if missing:
            _say(f"\nwarning: no final report from {', '.join(missing[:5])}{' ...' if len(missing) > 5 else ''}")
        elif not self.complete_collection():
            _say("\nwarning: some telemetry did not arrive before the summary")

    def summarise(self) -> int:
        import dataclasses

        from fleet import report
        from fleet.record import Record

        completed = getattr(self, "completed", 0)
        s, T = self.s, self.s.ticks
        rec = self.rec
        if completed < T:
            s2 = dataclasses.replace(s, run=dataclasses.replace(s.run, duration_s=completed * s.run.tick_s))
            n = completed + 1
            rec = Record(s2, rec.truth[:n], rec.sim[:n], rec.cmd[:n], rec.est[:n], rec.target[:n], rec.stats)
        wall = (self.t_end or time.monotonic()) - (self.t_first or time.monotonic())
        with warnings.catch_warnings():  # rows of crashed robots are NaN, as metrics expects
            warnings.simplefilter("ignore", RuntimeWarning)
            summ = report.summary(rec, transport="zenoh", clock=self.clock, seed=self.seed, wall_s=wall,
                                  extra=self.extra(completed))
        print(report.table(summ))
        report.write_json(summ, self.run_dir / "summary.json")
        self.write_node_reports()
        if self.args.summary_json:
            report.write_json(summ, self.args.summary_json)
        return 1 if self.stalled else 0  # stopped by a signal is a normal end

    def write_node_reports(self) -> None:
        """``<run-dir>/nodes.json``: every node's own report (CPU, memory, deadlines, ...)."""
        import dataclasses

        out = {}
        for c in self.children:
            r = self.stats.reports.get(c.nid)
            out[c.name] = {"pid": c.popen.pid if c.popen is not None else None, "exit_code": c.exit_code,
                           "crashed": c.crashed, "remote": c.remote, **({k: v for k, v in dataclasses.asdict(r).items() if k != "node"} if r else {})}
        (self.run_dir / "nodes.json").write_text(json.dumps(out, indent=1) + "\n")

    def extra(self, completed: int) -> dict[str, Any]:
        import resource

        reps = self.stats.reports
        robots = [r for nid, r in reps.items() if self.by_nid.get(nid) is not None and self.by_nid[nid].kind == "robot"]
        crashed = [c for c in self.children if c.crashed]
        ru = resource.getrusage(resource.RUSAGE_SELF)
        ticks_run = sum(r.ticks for r in reps.values())
        misses = sum(r.deadline_misses for r in reps.values())
        mean = lambda xs: float(sum(xs) / len(xs)) if xs else math.nan  # noqa: E731
        out: dict[str, Any] = {
            "ticks_completed": completed,
            "interrupted": self.interrupted or self.stalled,
            "processes": len(self.children),
            "robots_crashed": sum(1 for c in crashed if c.kind == "robot"),
            "crashed_nodes": ",".join(c.name for c in crashed),
            "malformed_dropped": sum(r.malformed for r in reps.values()) + (self.bus.malformed if hasattr(self, "bus") else 0),
            "messages_published": sum(n for d in self.stats.finals.values() for *_, n in d.counts),
            "live_changes": len(getattr(self, "forwarded", [])),
            "live_change_ticks": ",".join(str(k) for k, _ in getattr(self, "forwarded", [])),
            "time_to_first_tick_s": (self.t_first - self.t_launch + self.age_at_launch) if self.t_first else math.nan,
            "deadline_misses": misses,
            "deadline_miss_rate": misses / ticks_run if ticks_run else 0.0,
            "max_lateness_ms": max((r.max_lateness_ms for r in reps.values()), default=0.0),
            "cpu_s_total": sum(r.cpu_s for r in reps.values()) + ru.ru_utime + ru.ru_stime,
            "cpu_s_launcher": ru.ru_utime + ru.ru_stime,
            "cpu_s_launcher_run": time.process_time() - self.cpu_first if self.cpu_first is not None else math.nan,
            "cpu_s_robot_mean": mean([r.cpu_s for r in robots]),
            "cpu_s_robot_max": max((r.cpu_s for r in robots), default=math.nan),
            "wait_s_robot_mean": mean([r.wait_s for r in robots]),
            "sims_received_per_robot_tick": mean([r.spatial_received / r.ticks for r in robots if r.ticks]),
            "sims_outside_area": sum(r.outside_area for r in robots),
            "cell_changes_per_robot": mean([r.cell_changes for r in robots]),
            "compute_s_robot_mean": mean([r.compute_s for r in robots]),
            "rss_mb_robot_mean": mean([r.rss_mb for r in robots]),
            "rss_mb_max": max((r.rss_mb for r in reps.values()), default=math.nan),
            "pss_mb_robot_mean": mean([r.pss_mb for r in robots]),
            "pss_mb_total": sum(r.pss_mb for r in reps.values()) + _pss_mb(),
            "rss_mb_launcher": ru.ru_maxrss / 1024.0,
            "startup_s_max": max((r.startup_s for r in reps.values()), default=math.nan),
            "run_dir": str(self.run_dir),
        }
        if self.remote_ids:  # a split run: these robots ran on other hosts
            from fleet.multihost import id_ranges

            out["remote_robots"] = id_ranges(self.remote_ids)
        if self.clock == "realtime":
            out["rate"] = self.rate  # asked for; real_time_factor says what was achieved
        return out


def _node_name(kind: str, index: int) -> str:
    from fleet.runtime_messages import node_id, node_name

    return node_name(node_id(kind, index))


def _free_endpoint() -> str:
    from fleet.transport import free_endpoint

    return free_endpoint()


def _zenoh_threads() -> bool:
    """True if Zenoh's runtime threads run in this process (an open session)."""
    try:
        for tid in os.listdir("/proc/self/task"):
            with open(f"/proc/self/task/{tid}/comm") as f:
                if f.read().strip().split("-")[0] in ("net", "app", "rx", "tx", "acc"):
                    return True
    except OSError:
        pass
    return False


def _process_age_s() -> float:
    """Seconds since this process started (0 where /proc does not say)."""
    try:
        with open("/proc/self/stat") as f:
            start_ticks = int(f.read().rsplit(")", 1)[1].split()[19])
        with open("/proc/uptime") as f:
            uptime_s = float(f.read().split()[0])
        return max(0.0, uptime_s - start_ticks / os.sysconf("SC_CLK_TCK"))
    except (OSError, ValueError, IndexError):
        return 0.0


def _pss_mb() -> float:
    from fleet.process import pss_mb

    return pss_mb()


def _preload() -> None:
    """Import what every node needs, once, so that forked children start at once."""
    import fleet.process  # noqa: F401
    import fleet.robot  # noqa: F401
    import positioning.service  # noqa: F401
    import target.node  # noqa: F401


def _check_recording(args: argparse.Namespace) -> None:
    """Refuse, in one line, a viewer without a display or a viewer URL nothing listens at."""
    from fleet import recorder

    try:
        if getattr(args, "viewer", False) and not recorder.display_available():
            raise recorder.RecorderError(recorder.NO_DISPLAY)
        if getattr(args, "rerun_url", None):
            recorder.check_url(args.rerun_url)
    except (recorder.RecorderError, AttributeError) as exc:
        raise UsageError(str(exc)) from None


def _recorder_available() -> bool:
    import importlib.util

    try:
        return importlib.util.find_spec("fleet.recorder") is not None
    except (ImportError, ValueError):
        return False


def main(s: Any, args: argparse.Namespace) -> int:
    """``fleet run`` with ``--transport zenoh``: run the scenario, print the summary, return 0."""
    if args.robot_ids is not None:  # the router side of a split run: the other robots are remote
        from fleet import multihost

        multihost.check_ids(args.robot_ids, s.run.robots, f"scenario {s.name}")
    if args.rate is not None and not args.rate > 0:
        raise UsageError(f"--rate must be > 0, got {args.rate}")
    if not logging.getLogger().handlers:
        logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    return Launcher(s, args).execute()


# ----------------------------------------------------------------------------- fleet impair


def find_run(args: argparse.Namespace) -> tuple[str, str]:
    """(endpoint, run id) of the running fleet a tool talks to: ``--connect`` and ``--run``,
    or the ``run.json`` of ``--run-dir``, or of the newest live run under ``runs/``."""
    if args.connect and args.run:
        return args.connect, args.run
    if args.run_dir is not None:
        candidates = [Path(args.run_dir) / "run.json"]
    else:
        candidates = sorted(Path("runs").glob("*/run.json"), key=lambda p: p.stat().st_mtime, reverse=True)
    for path in candidates:
        try:
            info = json.loads(path.read_text())
            pid = int(info["launcher_pid"])
            os.kill(pid, 0)
            if not info.get("router_open"):
                continue
        except (OSError, ValueError, KeyError):
            continue
        return args.connect or info["endpoint"], args.run or info["run"]
    where = args.run_dir or "runs/"
    raise UsageError(f"no running fleet found in {where} (give --run-dir DIR, or --connect ENDPOINT and --run ID)")




def number_arg(lo: float, hi: float | None = None, hi_open: bool = False) -> Any:
    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not a number: '{text}'") from None
        ok = math.isfinite(v) and v >= lo and (hi is None or (v < hi if hi_open else v <= hi))
        if not ok:
            rng = f">= {lo:g}" if hi is None else f"in [{lo:g}, {hi:g}{')' if hi_open else ']'}"
            raise argparse.ArgumentTypeError(f"must be {rng}: '{text}'")
        return v
    return parse


def cmd_impair(args: argparse.Namespace) -> int:
    from fleet import messages as m
    from fleet import transport

    vals = {k: getattr(args, k) for k in ("loss", "burst_len", "latency_ms", "jitter_ms", "range_m")}
    if all(v is None for v in vals.values()):
        raise UsageError("fleet impair: nothing to change (give --loss, --burst-len, --latency-ms, --jitter-ms or --range-m)")
    msg = m.Impair(**{k: (-1.0 if v is None else v) for k, v in vals.items()})
    endpoint, run = find_run(args)
    try:
        transport.send_control(msg, connect=endpoint, run=run, at_s=args.at_s)
    except Exception as exc:  # zenoh.ZError: the router is gone
        raise UsageError(f"fleet impair: cannot reach {endpoint}: {exc}") from None
    when = "at the next tick" if args.at_s is None else f"at t = {args.at_s:g} s"
    print(f"sent to run {run} ({endpoint}), applied {when}: " +
          ", ".join(f"{k}={v:g}" for k, v in vals.items() if v is not None))
    return 0


def register(sub: Any) -> None:
    """Add ``fleet impair`` (live radio changes of a running fleet)."""
    p = sub.add_parser("impair", help="change the radio of a running fleet, live")
    p.add_argument("--loss", type=number_arg(0.0, 1.0, hi_open=True), help="long-run loss probability")
    p.add_argument("--burst-len", type=number_arg(1.0), help="mean burst length (1 = Bernoulli)")
    p.add_argument("--latency-ms", type=number_arg(0.0))
    p.add_argument("--jitter-ms", type=number_arg(0.0))
    p.add_argument("--range-m", type=number_arg(0.0))
    p.add_argument("--at-s", type=number_arg(0.0), help="apply at this sim time (default: the next tick)")
    p.add_argument("--run-dir", type=Path, help="the run's directory (default: the newest live run in runs/)")
    p.add_argument("--connect", help="the run's router endpoint (default: from run.json)")
    p.add_argument("--run", help="the run id (default: from run.json)")
    p.set_defaults(fn=cmd_impair)
