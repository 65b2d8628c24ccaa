"""Messages of the multi-process runtime: the lockstep clock, completion reports, node reports.

Every node of a run has a *node id* (:func:`fleet.nodes.node_id`). The per-node topics (``clock/done/<node id>``, ``runtime/<node id>/report``) carry it where the
data topics carry a robot id, so :func:`fleet.wire.messages.check_sender` checks them the same way.

A *manifest* lists what was published during one tick as ``(message type, robot id or -1,
cell id or -1, count)`` records; ``(type, robot id)`` names the topic (:func:`manifest_topic`),
the cell id (:func:`fleet.wire.cellid.cell_id`) the spatial cell it was published under, so that a
robot waits only for the simulator states of the cells it listens to. In a published tick a
record's robot id may be :data:`EVERY` (:func:`compact`): its count for every robot id of the run.
"""

from __future__ import annotations

import functools
from bisect import bisect_left
from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass
from itertools import chain
from typing import Any, ClassVar

from fleet.wire import keys
from fleet.wire import messages as m
from fleet.wire.cellid import NO_CELL

Manifest = tuple[tuple[int, int, int, int], ...]

# A record's robot id for the same count on the topic of every robot id of the run (0 .. robots
# - 1); a record of one id beside it adds to it, so one with a negative count says that id has
# fewer (:func:`compact`). Manifests are summed record by record as before (:func:`merge`).
EVERY = -2


def manifest_topic(msg_type: int, robot_id: int) -> str:
    """The topic a manifest record names."""
    cls = m.type_by_id(msg_type)
    return cls.TOPIC.format(robot_id=robot_id) if "{" in cls.TOPIC else cls.TOPIC


def manifest_entry(msg: Any) -> tuple[int, int]:
    """The ``(type, robot id)`` of a message, the key of its topic in a manifest."""
    return (msg.TYPE, getattr(msg, "robot_id", -1) if "{" in msg.TOPIC else -1)


def data_patterns() -> tuple[str, ...]:
    """Subscription patterns of every registered message but the runtime's own (a recorder
    that hears everything the nodes say)."""
    own = {Tick.TYPE, VehicleTick.TYPE, Done.TYPE, NodeReport.TYPE}
    return tuple(sorted({keys.pattern(c.TOPIC) for c in m.registered_types() if c.TYPE not in own}))


def merge(parts: Iterable[Manifest]) -> Manifest:
    """Sum several manifests into one, sorted (the same bytes whatever order they came in).
    On the lockstep barrier's path at every tick (the nodes' ``Done`` reports): where no two
    records name the same (type, robot id, cell), the common case (each node reports its
    own messages), the sorted records themselves, without a sum."""
    recs = sorted(chain.from_iterable(parts))
    named = [rec[:3] for rec in recs]  # (type, robot id, cell): what a record counts
    if len(set(named)) == len(named):
        return tuple(recs)
    tot: dict[tuple[int, int, int], int] = {}
    for t, r, cell, c in recs:
        tot[(t, r, cell)] = tot.get((t, r, cell), 0) + c
    return tuple((t, r, cell, c) for (t, r, cell), c in tot.items())


class _NodeTopic:
    """``robot_id`` for :func:`fleet.wire.messages.topic_of`: these topics are keyed by node id."""

    @property
    def robot_id(self) -> int:
        return self.node  # type: ignore[attr-defined]


@m.register
@dataclass(frozen=True)
class Tick:
    """Coordinator -> nodes. Lockstep: run tick ``tick`` once every message of ``manifest``
    (published during ``tick - 1``) that matches your subscriptions has arrived.
    Realtime: the single start message; ``epoch_s`` is the wall-clock time (``time.time``)
    of tick 0. ``final``: stop now (call ``finish``, report, exit)."""

    TYPE: ClassVar[int] = 10
    TOPIC: ClassVar[str] = keys.CLOCK_TICK
    tick: int
    final: bool
    epoch_s: float
    rate: float
    manifest: tuple[tuple[int, int, int, int], ...]


@m.register
@dataclass(frozen=True)
class VehicleTick(Tick):
    """Coordinator -> vehicles: the same tick, its manifest without the records of the
    vehicles' reports to the ground (``GROUND`` types, :func:`fleet.wire.messages.register`),
    which no vehicle subscribes to (:func:`vehicle_manifest`). Both copies list one message
    for each robot (every robot's truth, a fusion step's fixes) as one :data:`EVERY` record
    (:func:`compact`, :func:`published`): at 100 robots the whole tick holds ~100 records
    instead of ~360, the vehicles' ~100 or 2 instead of ~200 or ~100 (after a radio tick, after
    a camera frame). A vehicle whose subscriptions take a ground type listens to the whole tick
    (:func:`hears_ground`)."""

    TYPE: ClassVar[int] = 14
    TOPIC: ClassVar[str] = keys.CLOCK_VEHICLE_TICK


@functools.cache
def _is_ground(type_id: int) -> bool:
    try:
        return bool(getattr(m.type_by_id(type_id), "GROUND", False))
    except KeyError:  # not a type of this process: kept (a vehicle may know it)
        return False


def vehicle_manifest(manifest: Manifest) -> Manifest:
    """``manifest`` without the records of ``GROUND`` types (in the same order)."""
    return tuple(r for r in manifest if not _is_ground(r[0]))


@functools.cache
def per_robot(type_id: int) -> bool:
    """Whether message type ``type_id`` is published on one topic per robot id (a template, as
    :func:`manifest_entry` reads it, of a type without a node id: ``_NodeTopic``'s): the types
    whose records :func:`compact` may write as :data:`EVERY` records (and the run's checks accept
    so, :func:`fleet.wire.limits._record_kind`)."""
    cls = m.type_by_id(type_id)
    return "{" in cls.TOPIC and "node" not in cls.__dataclass_fields__


def compact(manifest: Manifest, robots: int) -> Manifest:
    """``manifest`` (merged: sorted, one record per type, robot id and cell) with the records
    of a per-robot type (:func:`per_robot`) in one cell (or none) written as one :data:`EVERY`
    record of their most common count among the robot ids ``0 .. robots - 1`` (0 for an id
    without one) and a record of the difference for each id whose count differs, where that is
    shorter: a fusion step's camera fixes, one for nearly every robot, become one record and
    one of -1 for each robot not seen. :func:`expand` gives the manifest back; sorted as
    :func:`merge` sorts. On the lockstep barrier's path at every tick: a type's records are
    found by bisection, and the common block (one message for each of most robots, no cell)
    is written without counting."""
    out: list[tuple[int, int, int, int]] = []
    i, n = 0, len(manifest)
    while i < n:
        t = manifest[i][0]
        end = bisect_left(manifest, (t + 1,), i)
        block, i = manifest[i:end], end
        if 2 * len(block) <= robots + 1 or not per_robot(t):  # no group of it could be shorter
            out.extend(block)
        elif all(cell == NO_CELL and c == 1 and 0 <= r < robots for _, r, cell, c in block):
            out.append((t, EVERY, NO_CELL, 1))
            out.extend((t, r, NO_CELL, -1) for r in sorted(set(range(robots)).difference(r for _, r, _, _ in block)))
        else:
            out.extend(_compact_block(block, robots))
    return tuple(sorted(out))


def _compact_block(block: Manifest, robots: int) -> list[tuple[int, int, int, int]]:
    """:func:`compact` of one type's records, whatever their cells and counts."""
    if 2 * max(Counter(cell for _, _, cell, _ in block).values()) <= robots + 1:  # simulator states: cells of a few each
        return list(block)
    t = block[0][0]
    groups: dict[int, dict[int, int]] = {}  # cell -> robot id -> count
    out = []
    for rec in block:
        _, r, cell, c = rec
        if 0 <= r < robots:
            groups.setdefault(cell, {})[r] = c
        else:
            out.append(rec)
    for cell, counts in groups.items():
        tally: dict[int, int] = {}
        for c in counts.values():
            tally[c] = tally.get(c, 0) + 1
        tally[0] = robots - len(counts) + tally.get(0, 0)
        every = max(tally, key=lambda c: (tally[c], c))
        if every == 0 or robots - tally[every] + 1 >= len(counts):  # not shorter
            out.extend((t, r, cell, c) for r, c in counts.items())
            continue
        out.append((t, EVERY, cell, every))
        out.extend((t, r, cell, counts.get(r, 0) - every) for r in range(robots) if counts.get(r, 0) != every)
    return out


def expand(manifest: Manifest, robots: int) -> Manifest:
    """The inverse of :func:`compact`: every :data:`EVERY` record as one record for each robot id
    ``0 .. robots - 1``, summed with the records of single ids; what sums to 0 is left out."""
    every = [(t, r, cell, c) for t, r, cell, c in manifest if r == EVERY]
    if not every:
        return manifest
    rest = tuple(rec for rec in manifest if rec[1] != EVERY)
    merged = merge([rest, tuple((t, r, cell, c) for t, _, cell, c in every for r in range(robots))])
    return tuple(rec for rec in merged if rec[3] != 0)


def vehicle_tick(t: Tick) -> VehicleTick:
    """The vehicles' copy of tick ``t`` (:class:`VehicleTick`)."""
    return VehicleTick(t.tick, t.final, t.epoch_s, t.rate, vehicle_manifest(t.manifest))


def published(t: Tick, robots: int) -> tuple[Tick, VehicleTick]:
    """Tick ``t`` as the clock of a run of ``robots`` robots publishes it: for every node with its
    manifest compacted (:func:`compact`: every robot's truth and telemetry, a fusion step's
    fixes, one record each), and the vehicles' copy of that (:func:`vehicle_tick`)."""
    whole = Tick(t.tick, t.final, t.epoch_s, t.rate, compact(t.manifest, robots))
    return whole, vehicle_tick(whole)


def hears_ground(patterns: Iterable[str]) -> bool:
    """Whether subscriptions ``patterns`` take any topic of a registered ``GROUND`` type (such
    a node needs the whole tick: the vehicles' one does not list what it waits for)."""
    pats = tuple(patterns)
    return any(
        keys.intersect(p, keys.pattern(c.TOPIC)) for c in m.registered_types() if getattr(c, "GROUND", False) for p in pats
    )


@m.register
@dataclass(frozen=True)
class Done(_NodeTopic):
    """Node -> coordinator: tick ``tick`` is finished and ``counts`` were published in it.
    With ``final`` the counts are the node's totals over the whole run (for the collector)."""

    TYPE: ClassVar[int] = 11
    TOPIC: ClassVar[str] = keys.CLOCK_DONE
    node: int
    tick: int
    final: bool
    counts: tuple[tuple[int, int, int, int], ...]


@m.register
@dataclass(frozen=True)
class NodeReport(_NodeTopic):
    """Node -> launcher, once at the end: what the process cost and how it kept time."""

    TYPE: ClassVar[int] = 12
    TOPIC: ClassVar[str] = keys.RUNTIME_REPORT
    node: int
    ticks: int  # ticks run
    cpu_s: float  # process CPU time (user + system)
    rss_mb: float  # peak resident set size
    pss_mb: float  # proportional set size at the end (shared pages split among their users)
    malformed: int  # payloads dropped: undecodable, wrong sender, missing stamp
    deadline_misses: int  # realtime: ticks that ended after the next tick was due
    max_lateness_ms: float  # realtime: worst overrun of a tick's deadline
    wait_s: float  # wall time spent waiting for the clock and for inputs
    compute_s: float  # wall time spent inside the node's tick() and finish()
    startup_s: float  # from process start to ready (subscribed, token declared)
    spatial_received: int  # samples on spatial topics (simulator states) the transport brought
    outside_area: int  # of those, discarded: from a cell outside the area of their tick
    cell_changes: int  # cell subscribers declared or undeclared as the node moved
    drops: tuple[tuple[int, int], ...] = ()  # (cause: index in fleet.wire.limits.CAUSES, samples dropped)
