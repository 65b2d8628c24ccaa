"""What the launcher collects of a run, and its summary (:class:`Collector`, :class:`Outcome`).

The collector fills a :class:`fleet.analysis.record.Record` with the truth, telemetry, target
and radio statistics the nodes publish, keeps each node's :class:`~fleet.wire.runtime.NodeReport`
and final :class:`~fleet.wire.runtime.Done`, waits at the end until the nodes' totals say it has
everything, and writes the summary (``summary.json``, ``nodes.json``, the table on stdout).
"""

from __future__ import annotations

import dataclasses
import json
import math
import resource
import time
import warnings
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any

from fleet import nodes
from fleet.analysis import summary as report
from fleet.analysis.record import Record, recorded_patterns
from fleet.runtime import multihost
from fleet.runtime.children import Child, say
from fleet.runtime.host import pss_mb
from fleet.runtime.outcome import Outcome
from fleet.runtime.supervisor import Supervisor
from fleet.runtime.transport import Bus
from fleet.wire import keys
from fleet.wire import messages as m
from fleet.wire.limits import CAUSES
from fleet.wire.runtime import Done, NodeReport, manifest_topic

COLLECT_TIMEOUT_S = 15.0  # end of run: wait this long for the nodes' last messages
COLLECT_QUIET_S = 5.0  # ... and, while messages still arrive, until none has come for this long
COLLECT_MAX_S = 300.0  # ... but no longer than this in all
POLL_S = 0.05  # the clocks and the end of the run: how long one look at the bus waits
KILL_SIGNALS = 2  # the signal that kills the children (Signals): their last messages will not come
MISSING_SHOWN = 5  # the warning about missing final reports names at most this many nodes
OVERLOAD_MISS = 0.05  # realtime: a run whose vehicles or a service miss more of their deadlines is overloaded
OVERLOAD_LAG_S = 1.0  # ... or whose vehicles' truth reached the launcher more than this late
KIB_PER_MB = 1024.0  # ru_maxrss is in KiB (Linux)


class Collector:
    """The run's :class:`Record` being filled, the nodes' reports and final ``Done``'s, and
    the summary made of them."""

    def __init__(self, s: Any, clock: str, rate: float, run_dir: Path, remote_ids: list[int], summary_json: Any):
        """``summary_json``: a second path for ``summary.json`` (``--summary-json``), or None."""
        self.seed = s.run.seed
        self.clock, self.rate, self.run_dir = clock, rate, run_dir
        self.remote_ids = remote_ids
        self.summary_json = summary_json
        self.truth_tick: dict[int, int] = {}  # robot id -> newest tick of its truth heard
        self.reports: dict[int, Any] = {}  # node id -> NodeReport
        self.finals: dict[int, Any] = {}  # node id -> final Done
        self.refused = 0  # collected states whose robot id or tick lies outside the run
        self.rec = Record.empty(s, nodes.initial_poses(s, self.seed), nodes.initial_inbox(s)[0])
        self.patterns = (*recorded_patterns(), keys.RUNTIME_REPORT_ALL)

    # -------------------------------------------------------------- what the bus says

    def on_final(self, msg: Done) -> None:
        self.finals[msg.node] = msg

    def on_report(self, msg: NodeReport) -> None:
        self.reports[msg.node] = msg

    def observe(self, msg: m.Message) -> None:
        """A collected data message: into the record (one whose robot id or tick lies
        outside the run is refused and counted as malformed)."""
        if self.rec.observe([msg]):
            self.refused += 1
        elif isinstance(msg, m.Truth) and msg.tick > self.truth_tick.get(msg.robot_id, 0):
            self.truth_tick[msg.robot_id] = msg.tick

    # -------------------------------------------------------------- the end

    def pose_of(self, robot: int) -> tuple[float, float, float]:
        """Robot ``robot``'s newest true pose collected ``(x, y, theta)`` (its start, if none)."""
        k = self.truth_tick.get(robot, 0)
        return tuple(float(v) for v in self.rec.truth[k, robot, :3])  # type: ignore[return-value]

    def complete_collection(self, bus: Bus) -> bool:
        """Every message the finished nodes' totals promise on a collected topic is here."""

        want: Counter[str] = Counter()
        for d in self.finals.values():
            for t, r, _, n in d.counts:
                topic = manifest_topic(t, r)
                if any(keys.matches(p, topic) for p in self.patterns):
                    want[topic] += n
        return all(bus.received[t] >= n for t, n in want.items())

    @staticmethod
    def _expected(sup: Supervisor, out: Outcome) -> list[Child]:
        """The nodes whose final report the summary waits for (a run stopped before tick 0
        does not wait for nodes that never came up)."""
        started = out.t_first is not None
        return [c for c in sup.children if c.in_barrier and not c.crashed and (started or c.ready)]

    def collect_rest(self, pump: Callable[[float], list[Any]], sup: Supervisor, bus: Bus, out: Outcome) -> None:
        """Until the expected nodes' final reports and everything they promise are here
        (``pump`` handles what the bus delivers), at most :data:`COLLECT_TIMEOUT_S`."""
        start = time.monotonic()
        deadline = start + COLLECT_TIMEOUT_S
        heard = sum(bus.received.values())
        while time.monotonic() < deadline and sup.signals.count < KILL_SIGNALS:
            pump(POLL_S)
            sup.supervise()
            now_heard = sum(bus.received.values())
            if now_heard > heard:  # a backlog is still draining (an overloaded run): wait on for it
                heard = now_heard
                deadline = min(max(deadline, time.monotonic() + COLLECT_QUIET_S), start + COLLECT_MAX_S)
            expected = self._expected(sup, out)
            if (
                all(c.finished for c in expected)
                and self.complete_collection(bus)
                and all(c.nid in self.reports for c in expected)
            ):
                return
        missing = [c.name for c in self._expected(sup, out) if not c.finished]
        if missing:
            say(
                f"\nwarning: no final report from {', '.join(missing[:MISSING_SHOWN])}"
                f"{' ...' if len(missing) > MISSING_SHOWN else ''}"
            )
        elif not self.complete_collection(bus):
            say("\nwarning: some telemetry did not arrive before the summary")

    def ran(self, sup: Supervisor) -> int:
        """Realtime: the ticks every live node ran, from their final reports; a vehicle whose
        final report never came counts with the ticks its truth says it ran, and another node
        without one is left out (a lost report never shortens the run to nothing)."""
        ticks = []
        for c in sup.children:
            if not c.in_barrier or c.crashed:
                continue
            final = self.finals.get(c.nid)
            if final is not None:
                ticks.append(final.tick)
            elif c.vehicle and c.index in self.truth_tick:
                ticks.append(self.truth_tick[c.index])
        return min(ticks, default=0)

    def summarise(self, sup: Supervisor, bus: Bus | None, out: Outcome) -> int:
        """Print and write the summary; the exit code (1 if the run stalled)."""
        completed = out.completed
        rec = self.rec.truncated(completed)
        wall = (out.t_end or time.monotonic()) - (out.t_first or time.monotonic())
        with warnings.catch_warnings():  # rows of crashed robots are NaN, as metrics expects
            warnings.simplefilter("ignore", RuntimeWarning)
            summ = report.summary(
                rec, transport="zenoh", clock=self.clock, seed=self.seed, wall_s=wall, extra=self.extra(completed, sup, bus, out)
            )
        print(report.table(summ))
        if summ.get("overload"):
            say(
                f"warning: this machine did not keep up with real time ({summ['overload']}): the run's timing "
                "is not the scenario's; for exact results run it in lockstep, with fewer robots, or at --rate below 1"
            )
        report.write_json(summ, self.run_dir / "summary.json")
        self.write_node_reports(sup.children)
        if self.summary_json:
            report.write_json(summ, self.summary_json)
        return 1 if out.stalled else 0  # stopped by a signal is a normal end

    def drops_by_cause(self, bus: Bus | None) -> dict[str, int]:
        """Every node's and the launcher's dropped samples, by cause."""
        tot: Counter[str] = Counter(bus.malformed_by_cause if bus is not None else {})
        for r in self.reports.values():
            tot.update(_causes(r.drops))
        if self.refused:
            tot["outside the run"] += self.refused
        return dict(tot)

    def write_node_reports(self, children: list[Child]) -> None:
        """``<run-dir>/nodes.json``: every node's own report (CPU, memory, deadlines, ...)."""
        out = {}
        for c in children:
            r = self.reports.get(c.nid)
            out[c.name] = {
                "pid": c.popen.pid if c.popen is not None else None,
                "exit_code": c.exit_code,
                "crashed": c.crashed,
                "remote": c.remote,
                **({k: v for k, v in dataclasses.asdict(r).items() if k not in ("node", "drops")} if r else {}),
                "dropped_by_cause": _causes(r.drops) if r else {},
            }
        (self.run_dir / "nodes.json").write_text(json.dumps(out, indent=1) + "\n")

    def extra(self, completed: int, sup: Supervisor, bus: Bus | None, out: Outcome) -> dict[str, Any]:
        """The runtime's own columns of the summary."""
        reps = self.reports
        robots = [r for nid, r in reps.items() if sup.by_nid.get(nid) is not None and sup.by_nid[nid].vehicle]
        crashed = [c for c in sup.children if c.crashed]
        ru = resource.getrusage(resource.RUSAGE_SELF)
        ticks_run = sum(r.ticks for r in reps.values())
        misses = sum(r.deadline_misses for r in reps.values())
        mean = lambda xs: float(sum(xs) / len(xs)) if xs else math.nan  # noqa: E731
        extra: dict[str, Any] = {
            "ticks_completed": completed,
            "interrupted": sup.signals.interrupted or out.stalled,
            "processes": len(sup.children),
            "robots_crashed": sum(1 for c in crashed if c.vehicle),
            "crashed_nodes": ",".join(c.name for c in crashed),
            "processes_restarted": sum(c.restarts for c in sup.children),
            "dropped_as_hung": sum(c.hung_drops for c in sup.children),
            "malformed_dropped": sum(r.malformed for r in reps.values())
            + (bus.malformed if bus is not None else 0)
            + self.refused,
            "malformed_by_cause": ", ".join(f"{c} {n}" for c, n in sorted(self.drops_by_cause(bus).items(), key=lambda x: -x[1])),
            "messages_published": sum(n for d in self.finals.values() for *_, n in d.counts),
            "live_changes": len(out.forwarded),
            "live_change_ticks": ",".join(str(k) for k, _ in out.forwarded),
            "time_to_first_tick_s": (out.t_first - out.t_launch + out.age_at_launch) if out.t_first else math.nan,
            "deadline_misses": misses,
            "deadline_miss_rate": misses / ticks_run if ticks_run else 0.0,
            "max_lateness_ms": max((r.max_lateness_ms for r in reps.values()), default=0.0),
            "cpu_s_total": sum(r.cpu_s for r in reps.values()) + ru.ru_utime + ru.ru_stime,
            "cpu_s_launcher": ru.ru_utime + ru.ru_stime,
            "cpu_s_launcher_run": time.process_time() - out.cpu_first if out.cpu_first is not None else math.nan,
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
            "pss_mb_total": sum(r.pss_mb for r in reps.values()) + pss_mb(),
            "rss_mb_launcher": ru.ru_maxrss / KIB_PER_MB,
            "startup_s_max": max((r.startup_s for r in reps.values()), default=math.nan),
            "run_dir": str(self.run_dir),
        }
        if self.remote_ids:  # a split run: these robots ran on other hosts
            extra["remote_robots"] = multihost.id_ranges(self.remote_ids)
        if self.clock == "realtime":
            extra["rate"] = self.rate  # asked for; real_time_factor says what was achieved
            vehicles = [r for r in robots if r.ticks]
            services = [
                r for nid, r in reps.items() if r.ticks and (c := sup.by_nid.get(nid)) is not None and nodes.is_service(c)
            ]
            extra["vehicle_deadline_miss_rate"] = sum(r.deadline_misses for r in vehicles) / max(
                sum(r.ticks for r in vehicles), 1
            )
            # (nan: no service's report came, e.g. lost with the others: "final reports lost" says so)
            extra["service_deadline_miss_rate"] = max((r.deadline_misses / r.ticks for r in services), default=math.nan)
            extra["truth_lag_max_s"] = out.truth_lag_max_s
            extra["reports_missing"] = sum(1 for c in self._expected(sup, out) if not c.finished)
            extra["overload"] = "; ".join(
                overload(
                    extra["vehicle_deadline_miss_rate"],
                    extra["service_deadline_miss_rate"],
                    out.truth_lag_max_s,
                    extra["reports_missing"],
                )
            )
        return extra


def overload(vehicle_miss: float, service_miss: float, truth_lag_s: float, reports_missing: int) -> list[str]:
    """Why a realtime run did not run as its scenario says (none: it did): its vehicles or a
    service (positioning, target) missed more than :data:`OVERLOAD_MISS` of their deadlines,
    the vehicles' truth reached the launcher more than :data:`OVERLOAD_LAG_S` behind the clock
    (late vehicles, or a backlog in the fabric), or final reports never came."""
    why = []
    if vehicle_miss > OVERLOAD_MISS:
        why.append(f"{vehicle_miss:.0%} of the vehicles' ticks late")
    if service_miss > OVERLOAD_MISS:
        why.append(f"{service_miss:.0%} of a service's ticks late")
    if truth_lag_s > OVERLOAD_LAG_S:
        why.append(f"truth up to {truth_lag_s:.1f} s behind the clock")
    if reports_missing:
        why.append(f"{reports_missing} final reports lost")
    return why


def _causes(drops: tuple[tuple[int, int], ...]) -> dict[str, int]:
    """A node report's drops by cause name (an index this side does not know: its number)."""
    return {CAUSES[i] if 0 <= i < len(CAUSES) else str(i): n for i, n in drops}
