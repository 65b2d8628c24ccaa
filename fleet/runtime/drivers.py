"""The launcher's two clock loops (:class:`ClockDriver`): from tick 0 to the end of a run.

The clock logic itself is :mod:`fleet.runtime.clock`; a driver feeds it what the bus delivers
(``Done`` reports, vanished nodes, crashes, control messages from tools, signals), publishes
what it answers, keeps the status line up to date and records the run's course in an
:class:`fleet.runtime.collector.Outcome`.
"""

from __future__ import annotations

import math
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
from fleet.wire.runtime import Done, Tick

STALL_S = 120.0  # lockstep: no tick completed for this long means something is wrong: stop
STOP_CUT_S = 2.0  # lockstep, after a signal: how long the final tick may take before it is cut
# realtime: tick 0 is this far in the future when the start message goes out, so that every
# node has it in time (a fixed part plus a part per process, measured on 2 cores)
EPOCH_LEAD_S = 0.2
EPOCH_LEAD_S_PER_NODE = 0.005
TICK_EPS_S = 1e-9  # realtime: slack when a control message's sim time is compared with a tick's (float sums)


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
    ):
        """``pump(timeout_s)`` handles what the bus delivers and returns ``Done`` reports and
        vanished children; ``requests`` are the control messages from tools it has queued
        (taken here); ``truth_tick``: robot id -> newest tick of its truth collected."""
        self.s, self.rate, self.bus, self.pump = s, rate, bus, pump
        self.requests = requests
        self.sup, self.progress, self.out = sup, progress, out
        self.truth_tick = truth_tick
        self.faults = faults.schedule(s)
        self.faults_said = -1  # fault changes are said up to this tick

    def fault_note(self, k: int) -> str:
        """Say the scheduled faults that began or ended up to tick ``k``; the ones in force."""
        if not self.faults.faults:
            return ""
        for j in range(self.faults_said + 1, k + 1):
            for change, spec in self.faults.changes(j):
                say(f"\nt = {j * self.s.run.tick_s:g} s (tick {j}): fault {'begins' if change == 'start' else 'ends'}: {spec}")
        self.faults_said = max(self.faults_said, k)
        return ", ".join(self.faults.active_specs(k))

    def kill_scheduled(self, ls: Lockstep, k: int) -> None:
        """Lockstep: before tick ``k`` goes out, SIGKILL the process of every robot the fault
        schedule kills at ``k`` for good (no restart follows: a restart needs the node's
        state, so such a kill stays inside the node) and stop waiting for it. Its node
        would publish nothing from ``k`` on anyway, so the run is the in-process one."""
        for f in self.faults.windows("kill"):
            if f.start != k or any(r.robot == f.robot for r in self.faults.windows("restart")):
                continue
            for c in self.sup.children:
                if c.vehicle and c.index == f.robot and c.popen is not None and not c.crashed and c.in_barrier:
                    c.popen.kill()
                    c.popen.wait()
                    self.sup.crash(c, f"killed by the fault schedule at tick {k}")
                    ls.members.discard(c.nid)

    # -------------------------------------------------------------- lockstep

    def publish_step(self, step: Any) -> None:
        k = step.tick.tick
        for msg in step.controls:
            self.bus.publish(msg, k - 1)
            say(f"\nforwarded {type(msg).__name__} at tick {k}: {msg}")
        self.bus.publish(step.tick)

    def lockstep(self) -> None:

        out, sup, signals = self.out, self.sup, self.sup.signals
        members = {c.nid for c in sup.children if c.in_barrier and not c.crashed}
        ls = Lockstep(self.s.ticks, members, self.s.run.tick_s)
        out.cpu_first = time.process_time()
        for req in self.requests:  # sent while the nodes were starting
            ls.request(req.msg, req.at_s)
        self.requests.clear()
        out.t_first = time.monotonic()
        self.publish_step(ls.start())
        last_k, last_change, last_sup = 0, time.monotonic(), 0.0
        stop_deadline = math.inf
        while not ls.finished:
            steps = []
            for item in self.pump(POLL_S):
                if isinstance(item, Done):
                    steps.append(ls.on_done(item))
                elif isinstance(item, Child):
                    steps.append(ls.drop(item.nid))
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
                        self.kill_scheduled(ls, step.tick.tick)
                    self.publish_step(step)
            self.progress.update(
                ls.completed * self.s.run.tick_s,
                now - out.t_first,
                sup.live_robots(),
                self.s.run.robots,
                ls.published,
                note=self.fault_note(ls.completed),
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

    # -------------------------------------------------------------- realtime

    def realtime(self) -> None:

        out, sup, signals = self.out, self.sup, self.sup.signals
        n = len(sup.children)
        epoch = time.time() + EPOCH_LEAD_S + EPOCH_LEAD_S_PER_NODE * n
        rt = Realtime(epoch, self.s.run.tick_s, self.rate)
        out.cpu_first = time.process_time()
        self.bus.publish(Tick(0, False, epoch, self.rate, ()))
        out.t_first = time.monotonic() + (epoch - time.time())
        queued: list[tuple[float, Any]] = []
        out.forwarded = []
        last_tick: dict[int, int] = {}
        last_sup = 0.0
        final_sent = False
        deadline = None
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
            for q in [q for q in queued if q[0] <= max(k_now, 0) * self.s.run.tick_s + TICK_EPS_S]:
                queued.remove(q)
                self.bus.publish(q[1], -1)  # delivered at each node's next tick
                out.forwarded.append((max(k_now + 1, 0), q[1]))
                say(f"\nforwarded {type(q[1]).__name__} at about tick {max(k_now + 1, 0)}: {q[1]}")
            barrier = [c for c in sup.children if c.in_barrier and not c.crashed]
            if all(c.finished for c in barrier):
                break
            if all(c.exited() for c in barrier):  # all gone: collect_rest waits for
                break  # what is still queued
            if signals.interrupted and not final_sent:
                # stop at the wall clock's tick, but a run behind the clock stops where its
                # vehicles are (+1), never past its end (a tick the nodes' run checks refuse)
                reached = max(self.truth_tick.values(), default=0) + 1
                self.bus.publish(Tick(min(max(k_now, 0), reached, self.s.ticks), True, epoch, self.rate, ()))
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
            self.progress.update(
                sim_s,
                time.time() - epoch,
                sup.live_robots(),
                self.s.run.robots,
                sum(self.bus.received.values()),
                note=self.fault_note(int(round(sim_s / self.s.run.tick_s))),
            )
        # the run lasts at least until its last tick's period is over
        out.t_end = max(time.monotonic(), out.t_first + rt.due(self.s.ticks) - epoch)
        barrier = [c for c in sup.children if c.in_barrier and not c.crashed]
        out.completed = min((last_tick.get(c.nid, 0) for c in barrier), default=0)
        if signals.interrupted:
            out.t_end = min(out.t_end, time.monotonic())
        self.progress.update(
            out.completed * self.s.run.tick_s,
            out.t_end - out.t_first,
            sup.live_robots(),
            self.s.run.robots,
            sum(self.bus.received.values()),
            force=True,
        )
