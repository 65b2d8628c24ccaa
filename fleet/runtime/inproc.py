"""The in-process fleet: every node in one process on an in-memory bus, lockstep clock.

Messages a node returns from tick ``k`` are delivered to the nodes whose subscriptions
match at tick ``k + 1``, in :func:`fleet.nodes.canonical` order, exactly what the Zenoh
transport does in lockstep; the radio's range gate, loss and latency act on the
receiving side inside each robot node, so both transports share them.
"""

from __future__ import annotations

import functools
import multiprocessing
import os
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor

from fleet import nodes, scenario
from fleet.analysis import metrics
from fleet.analysis.record import Record
from fleet.runtime import die_with_parent
from fleet.scenario import Scenario
from fleet.wire import keys
from fleet.wire import messages as m


class MemoryBus:
    """Routes messages by topic pattern; one inbox per node."""

    def __init__(self, members: list[nodes.Node]):
        self.members = members
        self._routes: dict[str, list[int]] = {}

    def route(self, msgs: list[m.Message]) -> list[list[m.Message]]:
        inboxes: list[list[m.Message]] = [[] for _ in self.members]
        for msg in msgs:
            topic = m.topic_of(msg)
            dest = self._routes.get(topic)
            if dest is None:
                dest = [i for i, n in enumerate(self.members) if any(keys.matches(p, topic) for p in n.subscriptions)]
                self._routes[topic] = dest
            for i in dest:
                inboxes[i].append(msg)
        return [nodes.canonical(b) for b in inboxes]


def run(
    s: Scenario,
    seed: int,
    on_tick: Callable[[int, list[m.Message]], None] | None = None,
    inject: dict[int, list[m.Message]] | None = None,
) -> tuple[Record, float]:
    """Run a scenario to its end; return the record and the wall time in seconds.

    ``inject`` maps a tick to extra messages (e.g. :class:`fleet.wire.messages.Impair`)
    delivered to their subscribers at that tick.
    """
    members = [nodes.build(kind, s, seed, i) for kind, i in nodes.fleet_specs(s)]
    bus = MemoryBus(members)
    init = nodes.initial_inbox(s)
    rec = Record.empty(s, nodes.initial_poses(s, seed), init[0])
    inboxes = bus.route(init)
    t0 = time.perf_counter()
    for k in range(s.ticks):
        if inject and k in inject:
            extra = bus.route(inject[k])
            inboxes = [nodes.canonical(a + b) for a, b in zip(inboxes, extra)]
        sent: list[m.Message] = []
        for node, inbox in zip(members, inboxes):
            sent.extend(node.tick(k, inbox))
        rec.observe(sent)
        if on_tick is not None:
            on_tick(k, sent)
        inboxes = bus.route(sent)
    for node in members:
        rec.observe(node.finish())
    return rec, time.perf_counter() - t0


def run_metrics(ref: str, over: dict | None, seed: int, sample_every_s: float = 0.0) -> dict:
    """Run one scenario (name or path, plus overrides) and return its metrics.

    Also returns the final true poses and target state under ``final_truth`` and
    ``final_target`` (lists), enough for checks on the end state, and, if
    ``sample_every_s`` > 0, the true ``(x, y, theta)`` of every vehicle at every multiple of
    it under ``truth_samples`` (a coarse trajectory, to compare runs within a tolerance).
    """
    s = scenario.load(ref)
    s = s.replace(**over) if over else s
    rec, wall = run(s, seed)
    out = metrics.compute(rec)
    out["wall_s"] = wall
    out["final_truth"] = rec.truth[-1].tolist()
    out["final_target"] = rec.target[-1].tolist()
    if sample_every_s > 0:
        out["truth_samples"] = rec.truth[:: max(1, round(sample_every_s / s.run.tick_s)), :, :3].tolist()
    return out


def sweep(jobs: list[tuple[str, dict | None, int]], workers: int | None = None, sample_every_s: float = 0.0) -> list[dict]:
    """Run independent ``(scenario, overrides, seed)`` jobs on all cores (spawned workers)
    with :func:`run_metrics`.

    Results come back in job order and are identical to running them one by one.
    """
    workers = workers or os.cpu_count() or 1
    one = functools.partial(run_metrics, sample_every_s=sample_every_s)
    if workers == 1 or len(jobs) == 1:
        return [one(*job) for job in jobs]
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(
        max_workers=min(workers, len(jobs)), mp_context=ctx, initializer=die_with_parent, initargs=(os.getpid(),)
    ) as pool:  # a worker ends with this process, even if it is killed
        return list(pool.map(one, *zip(*jobs)))
