"""The launcher's two clock loops (:class:`ClockDriver`): from tick 0 to the end of a run.

The clock logic itself is :mod:`fleet.runtime.clock`; a driver feeds it what the bus delivers
(``Done`` reports, vanished nodes, crashes, control messages from tools, signals), publishes
what it answers, keeps the status line up to date and records the run's course in an
:class:`fleet.runtime.collector.Outcome`.
"""

from __future__ import annotations

import math
import signal
import time
from collections.abc import Callable
from typing import Any

from fleet.runtime.children import Child, say
from fleet.runtime.clock import Lockstep, Realtime
from fleet.runtime.collector import COLLECT_TIMEOUT_S, POLL_S
from fleet.runtime.outcome import Outcome
from fleet.runtime.progress import Progress
from fleet.runtime.supervisor import SUPERVISE_S, Supervisor
from fleet.runtime.transport import Bus
from fleet.scenario import faults
from fleet.wire.messages import FaultCommand
from fleet.wire.runtime import Done, Tick, published

STALL_S = 120.0  # lockstep: no tick completed for this long means something is wrong: stop
STOP_CUT_S = 2.0  # lockstep, after a signal: how long the final tick may take before it is cut
# realtime: tick 0 is this far in the future when the start message goes out, so that every
# node has it in time (a fixed part plus a part per process, measured on 2 cores)
EPOCH_LEAD_S = 0.2
EPOCH_LEAD_S_PER_NODE = 0.005
TICK_EPS_S = 1e-9  # realtime: slack when a control message's sim time is compared with a tick's (float sums)
RESPAWN_WAIT_S = 5.0  # a restart: how long to wait for the old process's token and newest truth to be seen
RESTART_READY_S = 60.0  # lockstep: how long a restarted process may take to be up before its tick goes out
RESTART_LEAD_S = 3.0  # realtime: a restart after a kill starts its process this long (wall) before its tick


def publish_tick(bus: Bus, t: Tick, robots: int) -> None:
    """Publish clock message ``t`` of a run of ``robots`` robots for every node, and its copy
    for the vehicles (:func:`fleet.wire.runtime.published`)."""
    for msg in published(t, robots):
        bus.publish(msg)


class ClockDriver:
    """Runs a run's clock over the launcher's parts: :meth:`lockstep` or :meth:`realtime`."""

    def __init__(
        self,
        s: Any,
        rate: float,
        bus: Bus,
        pump: Callable[[float], list[Any]],
        requests: list[Any],
        sup: Supervisor,
        progress: Progress,
        out: Outcome,
        truth_tick: dict[int, int],
        respawn: Callable[[Child, dict[str, Any]], None],
        pose_of: Callable[[int], tuple[float, float, float]],
    ):
        """``pump(timeout_s)`` handles what the bus delivers and returns ``Done`` reports and
        vanished children; ``requests`` are the control messages from tools it has queued
        (taken here); ``truth_tick``: robot id -> newest tick of its truth collected;
        ``respawn(child, restart)`` starts a fresh process for a restart fault, at the pose
        ``pose_of(robot)`` (the newest truth collected)."""
        self.s, self.rate, self.bus, self._pump = s, rate, bus, pump
        self.requests = requests
        self.sup, self.progress, self.out = sup, progress, out
        self.truth_tick = truth_tick
        self.respawn, self.pose_of = respawn, pose_of
        self.faults = faults.schedule(s)
        self.faults_said = -1  # fault changes are said up to this tick
        self.held: list[Any] = []  # what the bus delivered while a fault was being carried out
        self.applied: set[tuple[int, str]] = set()  # (fault index, "start"/"end") carried out on processes
        self.epoch_s = 0.0

    def pump(self, timeout_s: float) -> list[Any]:
        items, self.held = self.held + self._pump(timeout_s if not self.held else 0.0), []
        return items

    def fault_note(self, k: int) -> str:
        """Say the scheduled faults that began or ended up to tick ``k``; the ones in force."""
        if not self.faults.faults:
            return ""
        for j in range(self.faults_said + 1, k + 1):
            for change, spec in self.faults.changes(j):
                say(f"\nt = {j * self.s.run.tick_s:g} s (tick {j}): fault {'begins' if change == 'start' else 'ends'}: {spec}")
        self.faults_said = max(self.faults_said, k)
        return ", ".join(self.faults.active_specs(k))

    # -------------------------------------------------------------- faults on processes

    def process_faults(self, k: int, ls: Lockstep | None = None) -> None:
        """Carry out on the processes the kills, restarts and freezes of the schedule due by
        tick ``k`` (lockstep: just before tick ``k`` goes out; realtime: at the wall clock's
        tick). A node whose kind acts on them is silent while killed or frozen anyway, so a
        lockstep run is the in-process one; here the process itself dies (SIGKILL), hangs
        (SIGSTOP, then SIGCONT at the end of the freeze) or starts afresh (a new process that
        joins at its restart tick). Remote robots keep the faults inside their nodes."""
        for i, f in enumerate(self.faults.faults):
            if f.kind not in ("kill", "restart", "freeze"):
                continue
            c = next((c for c in self.sup.children if c.vehicle and c.index == f.robot), None)
            if c is None or c.remote or not c.process_faults or c.popen is None:
                continue
            due = f.start
            if f.kind == "restart" and ls is None and c.crashed:  # realtime: start it up ahead of its tick
                due -= int(RESTART_LEAD_S * self.rate / self.s.run.tick_s)
            if due <= k and (i, "start") not in self.applied:
                self.applied.add((i, "start"))
                if f.kind == "kill" and not c.crashed:
                    self._kill(c, k, ls)
                    c.killed_at = k
                elif f.kind == "restart":
                    if not c.crashed:  # a reboot of a running robot
                        self._kill(c, k, ls)
                        c.killed_at = k
                    self._restart(c, f.start, ls)
                elif f.kind == "freeze" and not c.crashed:
                    c.popen.send_signal(signal.SIGSTOP)
                    c.frozen = True
                    say(f"\n{c.name} frozen at tick {k} (SIGSTOP, pid {c.popen.pid})")
            if f.kind == "freeze" and f.end <= k and f.end < self.s.ticks and (i, "end") not in self.applied:
                self.applied.add((i, "end"))
                if c.frozen and not c.crashed:
                    c.popen.send_signal(signal.SIGCONT)
                    c.frozen = c.hung = False
                    if ls is not None:
                        ls.members.add(c.nid)
                    say(f"\n{c.name} resumed at tick {k} (SIGCONT): back in the barrier")

    def live_faults(self, k: int, controls: Any) -> None:
        """Live faults (``fleet fault``) forwarded for tick ``k`` join the schedule the
        processes' faults are carried out from, as each node adds them to its own."""
        for msg in controls:
            if isinstance(msg, FaultCommand) and (live := faults.from_command(msg, k, self.s)) is not None:
                self.faults = self.faults.plus(*live)

    def thaw(self) -> None:
        """The run is over: resume every frozen process, so that it finishes and exits."""
        for c in self.sup.children:
            if c.frozen and c.popen is not None:
                c.popen.send_signal(signal.SIGCONT)
                c.frozen = False

    def _kill(self, c: Child, k: int, ls: Lockstep | None) -> None:
        c.popen.kill()
        c.popen.wait()
        self.sup.crash(c, f"killed by the fault schedule at tick {k}")
        c.frozen = c.hung = False
        if ls is not None:
            ls.members.discard(c.nid)

    def _wait(self, until: Callable[[], bool], timeout_s: float) -> bool:
        """Let the bus deliver (kept for the clock loop) until ``until()`` or the timeout."""
        deadline = time.monotonic() + timeout_s
        while not until() and time.monotonic() < deadline and not self.sup.signals.interrupted:
            self.held.extend(self._pump(POLL_S))
        return until()

    def _restart(self, c: Child, k: int, ls: Lockstep | None) -> None:
        """A fresh process for ``c`` whose first tick is ``k``, standing at its newest true pose."""
        # the old token must be gone (the new one has the same name), and (lockstep) the truth
        # it published last collected: the pose at its kill, where it has stood since
        last = c.killed_at if ls is not None else 0
        self._wait(lambda: not c.present and self.truth_tick.get(c.index, 0) >= last, RESPAWN_WAIT_S)
        pose = self.pose_of(c.index)
        c.ready = c.finished = c.crashed = c.frozen = c.hung = False
        c.gone_at = None
        self.respawn(c, {"tick": k, "pose": list(pose), "epoch_s": self.epoch_s, "rate": self.rate})
        c.restarts += 1
        say(
            f"\n{c.name} restarted for tick {k}: a fresh process (pid {c.popen.pid}) at ({pose[0]:.2f}, {pose[1]:.2f}, {pose[2]:.2f})"
        )
        if ls is None:
            return
        if self._wait(lambda: c.ready or c.popen.poll() is not None, RESTART_READY_S) and c.ready:
            ls.members.add(c.nid)
        else:
            self.sup.crash(c, f"its restarted process was not up within {RESTART_READY_S:g} s")

    def hung(self, ls: Lockstep, since_s: float) -> list[Any]:
        """Lockstep: drop the members that have not reported the tick in flight for
        ``run.hang_timeout_s`` since it went out (``since_s``); the steps that follow."""
        timeout = self.s.run.hang_timeout_s
        if ls.finished or time.monotonic() - since_s <= timeout:
            return []
        steps = []
        for nid in sorted(ls.members - ls.done.keys()):
            c = self.sup.by_nid.get(nid)
            if c is None or c.hung:
                continue
            c.hung = True
            c.hung_drops += 1
            why = "it is frozen by the fault schedule" if c.frozen else "a hung process?"
            say(
                f"\n{c.name} sent no Done for tick {ls.k} within {timeout:g} s ({why}): the clock goes on without it until it reports again"
            )
            steps.append(ls.drop(nid))
        return steps

    def back(self, ls: Lockstep, d: Done) -> Any:
        """Lockstep: a Done from a member dropped as hung (not frozen on purpose). Back, it
        skips the ticks it missed (:meth:`fleet.runtime.host.Host.lockstep`) and is taken
        back once it reports the tick in flight."""
        c = self.sup.by_nid.get(d.node)
        if d.final or c is None or not c.hung or c.frozen or c.crashed or d.node in ls.members:
            return None
        if d.tick < ls.k:
            if not c.catching_up:
                c.catching_up = True
                say(f"\n{c.name} reported tick {d.tick}: back in the barrier once it has caught up with tick {ls.k}")
            return None
        c.hung = c.catching_up = False
        ls.members.add(d.node)
        say(f"\n{c.name} caught up: back in the barrier at tick {ls.k}")
        return ls.on_done(d)

    # -------------------------------------------------------------- lockstep

    def publish_step(self, step: Any) -> None:
        k = step.tick.tick
        for msg in step.controls:
            self.bus.publish(msg, k - 1)
            say(f"\nforwarded {type(msg).__name__} at tick {k}: {_short(msg)}")
        publish_tick(self.bus, step.tick, self.s.run.robots)

    def lockstep(self) -> None:

        out, sup, signals = self.out, self.sup, self.sup.signals
        members = {c.nid for c in sup.children if c.in_barrier and not c.crashed}
        ls = Lockstep(self.s.ticks, members, self.s.run.tick_s)
        out.cpu_first = time.process_time()
        for req in self.requests:  # sent while the nodes were starting
            ls.request(req.msg, req.at_s)
        self.requests.clear()
        out.t_first = time.monotonic()
        self.process_faults(0, ls)
        self.publish_step(ls.start())
        tick_out = time.monotonic()
        last_k, last_change, last_sup = 0, time.monotonic(), 0.0
        stop_deadline = math.inf
        while not ls.finished:
            steps = []
            for item in self.pump(POLL_S):
                if isinstance(item, Done):
                    steps.append(ls.on_done(item) or self.back(ls, item))
                elif isinstance(item, Child):
                    steps.append(ls.drop(item.nid))
            steps.extend(self.hung(ls, tick_out))
            for req in self.requests:
                ls.request(req.msg, req.at_s)
            self.requests.clear()
            now = time.monotonic()
            if now - last_sup > SUPERVISE_S:
                steps.extend(ls.drop(c.nid) for c in sup.supervise())
                last_sup = now
            if signals.interrupted and not ls.stopping:
                steps.append(ls.stop())
                stop_deadline = now + STOP_CUT_S
            if now > stop_deadline:
                steps.append(ls.cut())
            if ls.k != last_k:
                last_k, last_change = ls.k, now
            elif now - last_change > STALL_S:
                say(f"\nerror: lockstep tick {ls.k} made no progress for {STALL_S:.0f} s; stopping")
                out.stalled = True
                steps.append(ls.cut())
            for step in steps:
                if step is not None:
                    if step.tick.final:
                        out.t_end = time.monotonic()
                    else:
                        self.live_faults(step.tick.tick, step.controls)
                        self.process_faults(step.tick.tick, ls)
                    self.publish_step(step)
                    tick_out = time.monotonic()
            note = self.fault_note(ls.completed)  # said as the ticks go by, the line or not
            if self.progress.due():
                self.progress.update(
                    ls.completed * self.s.run.tick_s,
                    now - out.t_first,
                    sup.live_robots(),
                    self.s.run.robots,
                    ls.published,
                    note=note,
                )
        self.progress.update(
            ls.completed * self.s.run.tick_s,
            (out.t_end or now) - out.t_first,
            sup.live_robots(),
            self.s.run.robots,
            ls.published,
            force=True,
        )
        out.completed = ls.completed
        out.forwarded = ls.forwarded
        self.thaw()

    # -------------------------------------------------------------- realtime

    def realtime(self) -> None:

        out, sup, signals = self.out, self.sup, self.sup.signals
        n = len(sup.children)
        epoch = time.time() + EPOCH_LEAD_S + EPOCH_LEAD_S_PER_NODE * n
        rt = Realtime(epoch, self.s.run.tick_s, self.rate)
        self.epoch_s = epoch
        out.cpu_first = time.process_time()
        publish_tick(self.bus, Tick(0, False, epoch, self.rate, ()), self.s.run.robots)
        out.t_first = time.monotonic() + (epoch - time.time())
        queued: list[tuple[float, Any]] = []
        out.forwarded = []
        last_tick: dict[int, int] = {}
        last_sup = 0.0
        final_sent = False
        deadline = None
        sim_s = 0.0  # what the slowest running vehicle's truth has reached, as the progress line shows
        while True:
            for item in self.pump(POLL_S):
                if isinstance(item, Done) and item.final:
                    last_tick[item.node] = item.tick  # the ticks it ran
            queued.extend((-math.inf if r.at_s is None else r.at_s, r.msg) for r in self.requests)
            self.requests.clear()
            now = time.monotonic()
            if now - last_sup > SUPERVISE_S:
                sup.supervise()
                last_sup = now
            k_now = rt.tick_at(time.time())
            if k_now >= 0 and not final_sent:
                self.process_faults(k_now)
            for q in [q for q in queued if q[0] <= max(k_now, 0) * self.s.run.tick_s + TICK_EPS_S]:
                queued.remove(q)
                self.bus.publish(q[1], -1)  # delivered at each node's next tick
                out.forwarded.append((max(k_now + 1, 0), q[1]))
                self.live_faults(max(k_now + 1, 0), [q[1]])
                say(f"\nforwarded {type(q[1]).__name__} at about tick {max(k_now + 1, 0)}: {_short(q[1])}")
            barrier = [c for c in sup.children if c.in_barrier and not c.crashed]
            if all(c.finished for c in barrier):
                break
            if all(c.exited() for c in barrier):  # all gone: collect_rest waits for
                break  # what is still queued
            if signals.interrupted and not final_sent:
                # stop at the wall clock's tick, but a run behind the clock stops where its
                # vehicles are (+1), never past its end (a tick the nodes' run checks refuse)
                reached = max(self.truth_tick.values(), default=0) + 1
                publish_tick(
                    self.bus, Tick(min(max(k_now, 0), reached, self.s.ticks), True, epoch, self.rate, ()), self.s.run.robots
                )
                final_sent = True
                deadline = now + COLLECT_TIMEOUT_S
            if deadline is not None and now > deadline:
                break
            # the slowest robot that runs (a killed or frozen one publishes no truth)
            k_up = max(k_now, 0)
            robots = [
                self.truth_tick.get(c.index, 0) for c in barrier if c.vehicle and self.faults.robot_down(c.index, k_up) is None
            ]
            sim_s = min(robots, default=0) * self.s.run.tick_s
            if robots and not final_sent:  # the vehicles' lateness and the fabric's backlog, together
                out.truth_lag_max_s = max(out.truth_lag_max_s, min(k_now, self.s.ticks) * self.s.run.tick_s - sim_s)
            note = self.fault_note(int(round(sim_s / self.s.run.tick_s)))  # said as the ticks go by
            if self.progress.due():
                self.progress.update(
                    sim_s, time.time() - epoch, sup.live_robots(), self.s.run.robots, sum(self.bus.received.values()), note=note
                )
        self.thaw()
        # the run lasts at least until its last tick's period is over
        out.t_end = max(time.monotonic(), out.t_first + rt.due(self.s.ticks) - epoch)
        barrier = [c for c in sup.children if c.in_barrier and not c.crashed]
        out.completed = min((last_tick.get(c.nid, 0) for c in barrier), default=0)
        if signals.interrupted:
            out.t_end = min(out.t_end, time.monotonic())
        done = all(c.nid in last_tick for c in barrier)  # else final Dones still on their way (or lost)
        self.progress.update(
            out.completed * self.s.run.tick_s if done else sim_s,
            out.t_end - out.t_first,
            sup.live_robots(),
            self.s.run.robots,
            sum(self.bus.received.values()),
            force=True,
        )


def _short(msg: Any, limit: int = 200) -> str:
    """A message for the log, cut at ``limit`` characters (a partition lists every robot)."""
    text = repr(msg)
    return text if len(text) <= limit else text[: limit - 3] + "..."
