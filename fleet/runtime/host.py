"""One node in its own OS process: ``python -m fleet.runtime.host --run-dir DIR --kind robot --index 3``.

The launcher writes ``run.json`` (run id, router endpoint, clock, rate, seed) and
``scenario.json`` into the run directory and starts one of these per node. The process
builds its node with :func:`fleet.nodes.build` (or the recorder), connects to the router as a
client, declares its subscribers and then its liveliness token, and runs the clock's loop:

* **lockstep**: on ``Tick(k, manifest)`` wait until every message of tick ``k - 1`` that the
  manifest lists on a topic this node subscribes to is here (counted per topic: Zenoh orders
  samples per publisher only), run ``node.tick(k, canonical(inbox))``, publish the outputs
  stamped ``k``, then ``Done(k, counts)``;
* **realtime**: tick ``k`` starts at ``epoch + k * tick_s / rate`` on the wall clock and gets
  whatever was published in earlier ticks and has arrived; late ticks run back to back and
  are counted as deadline misses.

A process started in the middle of a run (a robot restarted by the fault schedule: the
launcher passes ``--restart JSON`` with its first tick, its pose and the realtime clock's
epoch) ignores the ticks before its first one and runs that one on an empty inbox (a fresh
process has heard nothing, as :mod:`fleet.runtime.inproc` delivers it at a restart).

At the end (``Tick(final)``, or the last realtime tick) the node's ``finish()`` messages, a
:class:`fleet.wire.runtime.NodeReport` and a final ``Done`` with its totals are sent.
The process dies with the launcher (parent-death signal, plus a parent-pid check) and runs a
little nicer than it: the launcher is the router and the clock, everyone's critical path.

A vehicle listens to the vehicles' copy of each tick (:func:`tick_topic`): the same tick, its
manifest without the records of the vehicles' reports to the ground, which no vehicle waits for.

A vehicle's data arrives in one queue that Zenoh's thread fills (a direct
:class:`fleet.runtime.transport.Bus`), a service's or the recorder's in FIFO channels that
Zenoh fills without the GIL; only clock ticks wake the loop, but for a lockstep tick whose
inputs are not all here yet: it waits for them (a vehicle's wait ends when one comes).

A node with a listening area (a robot, ``area_for``; :mod:`fleet.sim.cells`) subscribes to the
simulator states of its area's cells only. After tick ``k`` it holds the cells of the areas
for ticks ``k`` and ``k + 1`` (declared before its ``Done(k)``, hence before anyone publishes
in tick ``k + 1``) and waits only for the manifest's states from cells of the area of their
tick; a state from another cell that slips through while subscriptions change is discarded,
so what the node hears is what :mod:`fleet.runtime.inproc` delivers.

``FLEET_PROFILE=DIR`` writes a CPU-time profile of every node's Python thread to
``DIR/<node>.prof`` (``FLEET_PROFILE_NODES=robot/0,positioning``: of those nodes only).
"""

from __future__ import annotations

import time

_T_START = time.time()  # before the imports below: a fresh interpreter's start-up is measured from here

import argparse
import cProfile
import ctypes
import json
import logging
import os
import resource
import signal
import sys
import traceback
from pathlib import Path
from typing import Any

from fleet import (
    nodes,
    scenario,
)
from fleet.runtime import auth, die_with_parent, transport
from fleet.runtime.clock import Realtime
from fleet.runtime.inbox import Inbox
from fleet.runtime.outbox import Outbox
from fleet.runtime.transport import Received
from fleet.wire import keys
from fleet.wire.limits import CAUSES
from fleet.wire.runtime import NodeReport, Tick, hears_ground

log = logging.getLogger("fleet.runtime.host")

PR_SET_NAME = 15  # prctl(2): the thread's name, as top and ps -o comm show it
TASK_COMM_LEN = 16  # the kernel keeps this many bytes of it, the final NUL included
NODE_NICE = 5  # vehicles (and the recorder) run this much nicer than the launcher
SERVICES_NICE_ENV = "FLEET_SERVICES_NICE"  # the services' niceness above the launcher's (default 0; benchmarks)
POLL_S = 0.25  # longest blocking wait: stop flag and parent checks run at least this often
STALL_LOG_S = 10.0  # log what a lockstep tick is still waiting for after this long
NODE_ZENOH_RUNTIME = (
    "(app: (worker_threads: 1), rx: (handover: app), tx: (handover: app), acc: (handover: app), net: (handover: app))"
)
DATA_POLL_S = (0.0002, 0.002)  # waiting for data (which wakes the wait): look at the wake items at least this
# often, backing off within this range
OBSERVER_DRAIN_S = 10.0  # lockstep, at the final tick: how long an observer waits for the inputs of
# the last tick completed (it logs every tick up to it)
OBSERVER_TAIL_PERIODS = 2  # realtime, after the last tick: an observer listens this many tick periods
# for that tick's messages, still on their way
MIN_WAIT_S = 1e-4  # shortest wait of that tail: a positive timeout, never a non-blocking look
EXIT_STOPPED = 143  # exit code when SIGTERM/SIGINT ended the loop: 128 + SIGTERM, as the shell reports it


def pss_mb() -> float:
    """This process's proportional set size in MB (NaN where /proc does not say)."""
    try:
        with open("/proc/self/smaps_rollup") as f:
            for line in f:
                if line.startswith("Pss:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return float("nan")


class _Stop:
    """Set by SIGTERM/SIGINT; the loops check it between waits."""

    def __init__(self) -> None:
        self.flag = False
        for sig in (signal.SIGTERM, signal.SIGINT):
            signal.signal(sig, self._set)

    def _set(self, signum: int, frame: Any) -> None:
        self.flag = True


class Host:
    """Runs one node on a bus under a clock; see the module docstring. What it hears is its
    :class:`~fleet.runtime.inbox.Inbox`, what it says its :class:`~fleet.runtime.outbox.Outbox`."""

    def __init__(
        self, node: Any, nid: int, s: Any, bus: Any, *, clock: str, stop: _Stop, parent_pid: int, restart: dict | None = None
    ):
        self.node, self.nid, self.s, self.bus = node, nid, s, bus
        self.restart = restart  # {"tick", "epoch_s", "rate"}: a process started in the middle of the run
        self.first_tick = int(restart["tick"]) if restart else 0
        self.clock, self.stop, self.parent_pid = clock, stop, parent_pid
        # an observer (the recorder) is outside the barrier: it sends no Done, and it logs every
        # tick up to the last one completed before it stops
        self.observer = not nodes.kind(node.kind).in_barrier
        self.inbox = Inbox(node, s, bus)
        self.outbox = Outbox(bus, nid, observer=self.observer)
        self.pending: list[Any] = []  # Tick messages not yet run
        self.newest_tick = self.first_tick - 1  # the newest non-final tick queued
        self.ticks_run = 0
        self.skipped = 0  # lockstep ticks that ran without this node (it hung)
        self.wait_s = 0.0
        self.compute_s = 0.0
        self.rt: Any = None  # the realtime clock, with its deadline statistics
        self.final_tick = 0
        self.startup_s = 0.0

    # -------------------------------------------------------------- helpers

    def inputs(self, t: Any) -> list[Any] | None:
        """Tick ``t.tick``'s inbox if every message its manifest promises is here, else None."""
        return self.inbox.inputs(t)

    def missing(self, t: Any) -> str:
        return self.inbox.missing(t)

    def _check_parent(self) -> None:
        if os.getppid() != self.parent_pid:
            log.warning("launcher %d is gone; exiting", self.parent_pid)
            self.stop.flag = True

    def receive(self, timeout_s: float, wake_only: bool = False, data_wakes: bool = False) -> None:
        """Wait up to ``timeout_s`` for samples and file them: ticks, data by stamp
        (``wake_only``: ticks only, for a wait whose data is read once the tick comes;
        ``data_wakes``: data ends the wait too; :meth:`fleet.runtime.transport.Bus.poll`'s)."""
        t0 = time.perf_counter()
        got = self.bus.poll(min(timeout_s, POLL_S), wake_only=wake_only, data_wakes=data_wakes)
        self.wait_s += time.perf_counter() - t0
        if not got:
            self._check_parent()
        for item in got:
            if not isinstance(item, Received):
                continue
            if isinstance(item.msg, Tick):
                self.on_tick(item.msg)
            else:
                self.inbox.add(item)

    def on_tick(self, t: Tick) -> None:
        """A clock message: queued if it is news. Ticks come in order from the one clock, so a
        tick no later than one already queued or run, or a second final one, is a copy
        (a replay on the wire) and is ignored."""
        if t.final:
            if not any(p.final for p in self.pending):
                self.pending.append(t)
        elif t.tick > self.newest_tick:
            self.newest_tick = t.tick
            self.pending.append(t)

    def run_tick(self, k: int, inbox: list[Any]) -> None:
        if self.rt is not None and hasattr(self.node, "behind_ticks"):
            # realtime: a node that does less when it falls behind the wall clock (the recorder)
            self.node.behind_ticks = max(0, int((time.time() - self.rt.due(k)) / self.rt.period_s))
        t0 = time.perf_counter()
        out = self.node.tick(k, inbox)
        self.compute_s += time.perf_counter() - t0
        self.inbox.follow(k)  # before Done(k): in force when tick k + 1 is published
        self.outbox.send(out, k, done=self.clock == "lockstep")  # the realtime clock waits for nobody
        self.ticks_run += 1

    # -------------------------------------------------------------- clocks

    def run(self) -> int:
        self.bus.subscribe(tick_topic(self.node), wake=True)
        self.inbox.subscribe()
        token = self.bus.alive(self.node.name)
        self.startup_s = time.time() - _T_START
        log.info("%s ready after %.2f s", self.node.name, self.startup_s)
        try:
            if self.clock == "lockstep":
                self.lockstep()
            else:
                self.realtime()
            if self.stop.flag:
                return EXIT_STOPPED
            self.finish()
            return 0
        finally:
            token.undeclare()

    def lockstep(self) -> None:
        waiting_since = time.monotonic()
        logged = False
        last_run = -1
        backoff = DATA_POLL_S[0]
        while not self.stop.flag:
            if not self.observer and any(t.final for t in self.pending):
                self.final_tick = next(t for t in self.pending if t.final).tick  # stop now
                return
            self._skip_missed()
            while self.pending:
                t = self.pending[0]
                if t.final:  # an observer logs every tick up to the last one completed
                    if t.tick > last_run:
                        self._drain_for(t, OBSERVER_DRAIN_S)
                    self.final_tick = t.tick
                    return
                inbox = [] if t.tick == self.first_tick > 0 else self.inbox.inputs(t)
                if inbox is None:
                    break
                self.pending.pop(0)
                self.run_tick(t.tick, inbox)
                self.inbox.prune(t.tick)
                self.final_tick = t.tick + 1
                last_run = t.tick
                waiting_since, logged = time.monotonic(), False
                backoff = DATA_POLL_S[0]
            if self.pending:  # the tick is here, some of its inputs are still on their way
                if not logged and time.monotonic() - waiting_since > STALL_LOG_S:
                    log.warning("tick %d still waiting for: %s", self.pending[0].tick, self.inbox.missing(self.pending[0]))
                    logged = True
                self.receive(backoff, data_wakes=True)
                backoff = min(2 * backoff, DATA_POLL_S[1])
            else:  # waiting for the next tick: its inputs are read once it is here
                self.receive(POLL_S, wake_only=True)
                if self.pending:  # and they came before it (most ticks, all of them: no second look)
                    self.receive(0.0)

    def _skip_missed(self) -> None:
        """A barrier member has one tick at a time: several queued means the clock went on
        without it (a hung or frozen process, dropped and now back): the ticks it missed are
        gone, as they are for a real process that hung; it runs the newest (its plant has
        stood still meanwhile). An observer logs every tick and skips none."""
        ticks = [t for t in self.pending if not t.final]
        if self.observer or len(ticks) < 2:
            return
        self.skipped += len(ticks) - 1
        log.warning("ticks %d-%d ran without this node; going on from tick %d", ticks[0].tick, ticks[-2].tick, ticks[-1].tick)
        self.pending = [ticks[-1]] + [t for t in self.pending if t.final]
        self.inbox.prune(ticks[-1].tick - 1)

    def _drain_for(self, t: Any, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while (inbox := self.inbox.inputs(t)) is None and time.monotonic() < deadline and not self.stop.flag:
            self.receive(DATA_POLL_S[1])
        if inbox is not None:
            self.node.tick(t.tick, inbox)

    def realtime(self) -> None:
        start = Tick(self.first_tick, False, self.restart["epoch_s"], self.restart["rate"], ()) if self.restart else None
        while start is None and not self.stop.flag:
            self.receive(POLL_S)
            for t in self.pending:
                if t.final:
                    return
                start = t
            self.pending.clear()
        if start is None:
            return

        clock = self.rt = Realtime(start.epoch_s, self.s.run.tick_s, start.rate)
        period = clock.period_s
        for k in range(self.first_tick, self.s.ticks):
            due = clock.due(k)
            # until the tick is due only the clock is listened to; what arrived meanwhile is
            # collected once, when the tick is due
            while (now := time.time()) < due and not self.stop.flag:
                self.receive(due - now, wake_only=True)
                if any(t.final for t in self.pending):
                    return
            if self.stop.flag:
                return
            self.receive(0.0)
            inbox = self.inbox.arrived(k)
            self.run_tick(k, [] if k == self.first_tick > 0 else inbox)
            self.final_tick = k + 1
            clock.ended(k, time.time())
            self.receive(0.0, wake_only=True)  # a final tick?
            if any(t.final for t in self.pending):
                return
        if self.observer:  # the last tick's messages are still on their way
            deadline = time.time() + OBSERVER_TAIL_PERIODS * period
            while time.time() < deadline:
                self.receive(max(deadline - time.time(), MIN_WAIT_S))
            self.node.tick(self.s.ticks, self.inbox.rest())

    # -------------------------------------------------------------- the end

    def finish(self) -> None:
        k = self.final_tick
        self.outbox.send(self.node.finish(), k)
        report = self.report()
        self.outbox.send([report], k)
        self.outbox.done_final(k)
        if not self.bus.flush():  # through to the router before the session closes
            log.warning("the router did not confirm this node's last samples within %.0f s: they may be lost", transport.FLUSH_S)
        log.info(
            "%s finished: %d ticks, %.2f s CPU, %d malformed, %d deadline misses",
            self.node.name,
            self.ticks_run,
            report.cpu_s,
            report.malformed,
            report.deadline_misses,
        )

    def report(self) -> NodeReport:
        """What this process cost and how it kept time, so far."""
        ru = resource.getrusage(resource.RUSAGE_SELF)
        misses, late_s = (self.rt.misses, self.rt.max_late_s) if self.rt is not None else (0, 0.0)
        spatial = sum(n for topic, n in self.bus.received.items() if keys.is_spatial(topic))
        return NodeReport(
            self.nid,
            self.ticks_run,
            ru.ru_utime + ru.ru_stime,
            ru.ru_maxrss / 1024.0,
            pss_mb(),
            self.bus.malformed,
            misses,
            late_s * 1e3,
            self.wait_s,
            self.compute_s,
            self.startup_s,
            spatial,
            self.inbox.outside_area,
            self.bus.cell_changes,
            tuple((CAUSES.index(c), n) for c, n in sorted(self.bus.malformed_by_cause.items()) if c in CAUSES),
        )


def tick_topic(node: Any) -> str:
    """The clock topic ``node`` listens to: a vehicle's tick (its manifest without the
    vehicles' reports to the ground, :class:`fleet.wire.runtime.VehicleTick`) for a vehicle
    that subscribes to none of them; the whole tick for every other node."""
    if nodes.kind(node.kind).vehicle and not hears_ground(node.subscriptions):
        return keys.CLOCK_VEHICLE_TICK
    return keys.CLOCK_TICK


def node_nice(k: nodes.Kind) -> int:
    """How much nicer than the launcher a node of kind ``k`` runs: 0 for the services every
    vehicle waits for (a non-vehicle kind in the lockstep barrier: the positioning service,
    the target), :data:`NODE_NICE` for the rest (vehicles, the recorder).

    The launcher (router, clock, collector) and the services stand for the testbed's shared
    hardware (radio, cameras and fusion center, target); each vehicle for its own computer.
    Under CFS a thread's share is its weight over the weights of all runnable threads, so a
    service at the vehicles' priority gets ~1/N of a core while N vehicles are runnable: at
    60 robots on 2 cores the positioning service was late on 61-77 % of its frames (up to
    3.7-10 s) and 53-67 % of the robots' ticks ran on dead reckoning; at the launcher's
    priority, 3-7 % and 1-16 % (README, Performance). An overloaded run then shows as the vehicles' deadline
    misses, which the summary counts, instead of stale cameras. ``FLEET_SERVICES_NICE`` sets the
    services' niceness instead (``fleet bench scale --services-nice 0,5`` compares)."""
    return services_nice() if nodes.is_service(k) else NODE_NICE


def services_nice() -> int:
    """``FLEET_SERVICES_NICE`` (0 to 19; unset or empty: 0); ``ValueError`` with the line to say otherwise."""
    text = os.environ.get(SERVICES_NICE_ENV) or "0"
    if not (text.isdigit() and int(text) <= 19):
        raise ValueError(f"{SERVICES_NICE_ENV}={text!r}: the services' niceness is an integer from 0 to 19")
    return int(text)


def host_main(
    run_dir: Path, kind: str, index: int, parent_pid: int, s: Any = None, restart: dict | None = None, gate: Any = None
) -> int:
    """Build the node described by ``run_dir`` and run it; the process's exit code.

    ``s``: the scenario, if the caller has it already (a forked child inherits the
    launcher's validated copy); otherwise it is read from ``scenario.json``. ``restart``:
    ``{"tick", "pose", "epoch_s", "rate"}`` of a process started in the middle of the run.
    ``gate``: the launcher's :class:`fleet.runtime.children.Gate` (a forked node), waited on
    before connecting."""
    die_with_parent(parent_pid)
    try:
        os.nice(node_nice(nodes.kind(kind)))
    except OSError:
        pass
    _set_name(f"fleet:{nodes.node_name(nodes.node_id(kind, index)).replace('/', '')}")
    logging.basicConfig(
        level=logging.INFO,
        stream=sys.stderr,
        force=True,
        format="%(asctime)s.%(msecs)03d %(levelname)s %(name)s: %(message)s",
        datefmt="%H:%M:%S",
    )
    cfg = json.loads((run_dir / "run.json").read_text())
    if restart:
        cfg["pose"] = tuple(float(v) for v in restart["pose"])  # where the vehicle stands (nodes.RunContext)
        cfg["restart_tick"] = int(restart["tick"])  # and the tick it starts afresh at

    # Zenoh's runtimes on one worker thread (default: 9 threads): a node has one link and a
    # few samples a tick; fewer threads cut ~15 % of a robot's CPU. ZENOH_RUNTIME overrides.
    os.environ.setdefault("ZENOH_RUNTIME", NODE_ZENOH_RUNTIME)

    if s is None:
        s = scenario.from_dict(json.loads((run_dir / "scenario.json").read_text()))
    node = nodes.build(kind, s, int(cfg["seed"]), index, nodes.RunContext(run_dir, cfg["run"], cfg))
    # until the session is open SIGTERM simply ends the process; from then on it ends the
    # loop, so that the session is closed on the way out
    cred = auth.read_credential(auth.credential_path(run_dir, auth.user_of(node.name))) if cfg.get("auth") else None
    ca = Path(cfg["tls_ca"]) if cfg.get("tls_ca") else None
    if gate is not None:  # the node is built: wait for the router instead of retrying to reach it
        gate.wait()
    conf = transport.client_config([cfg["endpoint"]], cred, ca)
    with transport.closing(transport.open_session(conf, timeout_s=60.0)) as session:
        stop = _Stop()
        secret = bytes.fromhex(cfg["secret"]) if cfg.get("secret") else None
        bus = transport.Bus(
            session,
            cfg["run"],
            s.radio.cell_m,
            transport.run_limits(s),
            secret,
            lossy=cfg["clock"] == "realtime",
            direct=nodes.kind(kind).vehicle,
            declare_keys=cfg["clock"] == "lockstep",
        )
        host = Host(
            node, nodes.node_id(kind, index), s, bus, clock=cfg["clock"], stop=stop, parent_pid=parent_pid, restart=restart
        )
        prof_dir = os.environ.get("FLEET_PROFILE")  # development aid: cProfile every node
        only = os.environ.get("FLEET_PROFILE_NODES")  # or only these (comma-separated names)
        if not prof_dir or (only and node.name not in only.split(",")):
            return host.run()
        prof = cProfile.Profile(time.thread_time)  # this thread's CPU: waiting and Zenoh's threads excluded
        try:
            return prof.runcall(host.run)
        finally:
            prof.dump_stats(str(Path(prof_dir) / f"{node.name.replace('/', '-')}.prof"))


def _set_name(name: str) -> None:
    """The name ``top`` and ``ps -o comm`` show (a forked child would look like its launcher)."""
    try:
        ctypes.CDLL(None).prctl(PR_SET_NAME, name.encode()[: TASK_COMM_LEN - 1], 0, 0, 0)
    except (OSError, AttributeError):
        pass


def run_forked(run_dir: Path, kind: str, index: int, parent_pid: int, log_path: Path, s: Any, gate: Any = None) -> None:
    """Entry point of a node forked from the launcher (before the launcher opened any Zenoh
    session): detach into its own process group, log to ``log_path``, run, ``_exit``."""
    global _T_START
    _T_START = time.time()  # before the imports below: a fresh interpreter's start-up is measured from here
    rc = 1
    try:
        os.setpgid(0, 0)
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, signal.SIG_DFL)
        fd = os.open(log_path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
        null = os.open(os.devnull, os.O_RDONLY)
        os.dup2(null, 0)
        os.dup2(fd, 1)
        os.dup2(fd, 2)
        os.close(fd)
        os.close(null)
        rc = host_main(run_dir, kind, index, parent_pid, s, gate=gate)
    except SystemExit as exc:
        rc = exc.code if isinstance(exc.code, int) else 1
    except BaseException:
        traceback.print_exc()
        rc = 1
    finally:
        try:
            sys.stdout.flush()
            sys.stderr.flush()
        finally:
            os._exit(rc)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m fleet.runtime.host", description="Run one node of a fleet run.")
    p.add_argument("--run-dir", type=Path, required=True)
    p.add_argument("--kind", required=True)
    p.add_argument("--index", type=int, default=0)
    p.add_argument("--parent-pid", type=int, required=True)
    p.add_argument("--restart", type=json.loads, default=None, help='a restart: {"tick", "pose", "epoch_s", "rate"}')
    args = p.parse_args(argv)
    return host_main(args.run_dir, args.kind, args.index, args.parent_pid, restart=args.restart)


if __name__ == "__main__":
    sys.exit(main())
