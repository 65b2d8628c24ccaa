"""What one node process hears: data samples binned by tick and topic, and the manifest accounting.

:class:`Inbox` files every stamped data sample under the tick it was published in and its
topic. Under the lockstep clock, :meth:`Inbox.inputs` gives tick ``k``'s inbox once every
message of tick ``k - 1`` that the manifest lists on a topic the node subscribes to is here
(counted per topic: Zenoh orders samples per publisher only); under the realtime clock,
:meth:`Inbox.arrived` gives whatever was published before tick ``k`` and has arrived.

A node with a listening area (a robot, ``area_for``; :mod:`fleet.sim.cells`) subscribes to the
simulator states of its area's cells only. After tick ``k`` it holds the cells of the areas
for ticks ``k`` and ``k + 1`` (:meth:`Inbox.follow`, called before its ``Done(k)``, hence
before anyone publishes in tick ``k + 1``) and waits only for the manifest's states from
cells of the area of their tick; a state from another cell that slips through while
subscriptions change is discarded (and counted), and a second copy of a state (it came through
two subscribers while an area of every cell and one of cells swap) is filed once, so what the
node hears is what :mod:`fleet.runtime.inproc` delivers.
"""

from __future__ import annotations

from bisect import bisect_left
from typing import Any

from fleet import nodes
from fleet.runtime.transport import Received
from fleet.sim.cells import cell_id
from fleet.wire import keys
from fleet.wire import messages as m
from fleet.wire.runtime import EVERY, Manifest, manifest_topic

AREA_IDS_CACHE_MAX = 16  # areas whose cell ids are kept: a robot's area changes as it moves, so
# the cache is cleared beyond this rather than grown without bound
WANTED_CACHE_MAX = 8  # (manifest, area) pairs whose wanted entries are kept: a small run has a
# handful of distinct manifests and areas; cleared beyond this
ALL_IDS = "all"  # Inbox._type_interest: every robot id of a message type
UNNAMED_ID = 1 << 40  # a robot id no subscription names: matching it means a wildcard over the id
MISSING_SHOWN = 8  # a stall log names at most this many topics still short of their count


class Inbox:
    """One node's received data, binned by stamp and topic; see the module docstring."""

    def __init__(self, node: Any, s: Any, bus: Any):
        self.node, self.bus = node, bus
        self.robots = s.run.robots  # the robot ids an EVERY record of a manifest stands for
        self._wants_cache: dict[str, bool] = {}
        self._wanted_cache: dict[tuple[int, Any], tuple[Manifest, list[tuple[str, int]]]] = {}
        self._record_topic: dict[tuple[int, int], str | None] = {}  # (type, id) -> its topic, if wanted
        self._interest: dict[int, Any] = {}  # type id -> the robot ids of it this node may want
        self._area_ids: dict[frozenset[Any], frozenset[int]] = {}  # area -> its cell ids
        self.bins: dict[int, dict[str, list[Any]]] = {}  # stamp -> topic -> messages, in arrival order
        self.initial = [msg for msg in nodes.initial_inbox(s) if self.wants(m.topic_of(msg))]
        area_for = getattr(node, "area_for", None)
        self.area_for = area_for if area_for is not None and area_for(0) is not None else None
        self.spatial = [p for p in node.subscriptions if keys.is_spatial(p)] if self.area_for else []
        self.outside_area = 0  # spatial samples from outside the area, discarded
        self._held: Any = ()  # the cells last subscribed to (None: every cell; (): none yet)

    # -------------------------------------------------------------- subscriptions

    def wants(self, topic: str) -> bool:
        w = self._wants_cache.get(topic)
        if w is None:
            w = any(keys.matches(p, topic) for p in self.node.subscriptions)
            self._wants_cache[topic] = w
        return w

    def subscribe(self) -> None:
        """Declare the node's data subscribers: spatial ones to the cells of tick 0's area."""
        for pat in self.node.subscriptions:
            if pat in self.spatial:
                self._held = self.area_for(0)
                self.bus.set_cells(pat, self._held, counted=False)
            else:
                self.bus.subscribe(pat)

    def follow(self, k: int) -> None:
        """After tick ``k``: hold the cells of the areas for ticks ``k`` and ``k + 1`` (most
        ticks, the cells held already)."""
        if self.area_for is not None:
            a, b = self.area_for(k), self.area_for(k + 1)
            cells = None if a is None or b is None else a if a is b else a | b  # None: every cell
            if cells == self._held:
                return
            self._held = cells
            for pat in self.spatial:
                self.bus.set_cells(pat, cells)

    # -------------------------------------------------------------- filing

    def add(self, item: Received) -> None:
        """File a data sample under its stamp and topic (unstamped: dropped; outside the
        area of its tick: discarded)."""
        if item.stamp is None:
            self.bus.drop("bad stamp", item.topic, "none")
            return
        if item.cell is not None and self.area_for is not None:
            area = self.area_for(item.stamp)
            if area is not None and item.cell not in area:
                self.outside_area += 1
                return
        held = self.bins.setdefault(item.stamp, {}).setdefault(item.topic, [])
        if item.cell is not None and held and item.msg in held:
            return  # a broadcast is sent once per stamp: a copy that came through a second subscriber
        held.append(item.msg)

    # -------------------------------------------------------------- lockstep: the manifest

    def wanted(self, manifest: Manifest, k: int) -> list[tuple[str, int]]:
        """The (topic, count) entries of tick ``k``'s manifest this node subscribes to, in its
        area, in manifest order (cached: a small run has a handful of distinct manifests)."""
        area = self.area_for(k) if self.area_for is not None else None
        # keyed by the manifest's identity, not its value: hashing a tuple of hundreds of
        # records cost more than the walk saved; the codec hands out one tuple for the same
        # bytes, and an entry holds its manifest, so the id is not another's while it is here
        hit = self._wanted_cache.get((id(manifest), area))
        w = hit[1] if hit is not None and hit[0] is manifest else None
        if w is None:
            ids = self._area_ids.get(area) if area is not None else None
            if area is not None and ids is None:
                if len(self._area_ids) > AREA_IDS_CACHE_MAX:
                    self._area_ids.clear()
                ids = self._area_ids[area] = frozenset(cell_id(c) for c in area)
            w = self._walk(manifest, ids)
            if len(self._wanted_cache) > WANTED_CACHE_MAX:
                self._wanted_cache.clear()
            self._wanted_cache[(id(manifest), area)] = (manifest, w)
        return w

    def _walk(self, manifest: Manifest, ids: frozenset[int] | None) -> list[tuple[str, int]]:
        """:meth:`wanted` uncached. The manifest is sorted by (type, robot id, cell), so the
        records of a type this node never subscribes to (most of a large run's: every robot's
        truth and telemetry, the others' fixes) are skipped by bisection, not read. An
        :data:`fleet.wire.runtime.EVERY` record counts for each robot id of the run
        (a published tick, :func:`fleet.wire.runtime.compact`)."""
        counts: dict[str, int] = {}
        topics = self._record_topic
        i, n = 0, len(manifest)
        while i < n:
            typ = manifest[i][0]
            end = bisect_left(manifest, (typ + 1,), i)
            which = self._type_interest(typ)
            if which is not None:  # every id of the type, or these ids
                e = i  # EVERY records sort first in their type: each counts for every id
                while e < end and manifest[e][1] == EVERY:
                    e += 1
                every = manifest[i:e]
                if which == ALL_IDS:
                    block: Any = manifest[i:end]
                    if every:
                        spread = [(typ, rid, cell, c) for rid in range(self.robots) for _, _, cell, c in every]
                        block = spread + list(manifest[e:end])
                else:
                    block = []
                    for rid in which:
                        if every and 0 <= rid < self.robots:
                            block.extend((typ, rid, cell, c) for _, _, cell, c in every)
                        j = bisect_left(manifest, (typ, rid), i, end)
                        while j < end and manifest[j][1] == rid:
                            block.append(manifest[j])
                            j += 1
                if ids is not None:  # a spatial type's states from outside the area: not waited for
                    block = [r for r in block if r[2] < 0 or r[2] in ids]
                for _, rid, _, c in block:
                    topic = topics.get((typ, rid), "")
                    if topic == "":
                        t = manifest_topic(typ, rid)
                        topic = topics[(typ, rid)] = t if self.wants(t) else None
                    if topic is not None:
                        counts[topic] = counts.get(topic, 0) + c
            i = end
        return [(topic, c) for topic, c in counts.items() if c > 0]  # 0: an EVERY record's, less one

    def _type_interest(self, typ: int) -> Any:
        """Which robot ids of message type ``typ`` this node may subscribe to: ``None`` (none),
        :data:`ALL_IDS` (every one, or it cannot tell), or a sorted tuple of the ids its
        patterns name; worked out once per type. Every record of those ids is still matched
        against the subscriptions one by one (:meth:`_walk`): this only skips the others."""
        got = self._interest.get(typ, Ellipsis)
        if got is Ellipsis:
            got = self._interest[typ] = _interest(m.type_by_id(typ).TOPIC, self.node.subscriptions)
        return got

    def inputs(self, t: Any) -> list[Any] | None:
        """Tick ``t.tick``'s inbox if every message its manifest promises is here, else None."""
        b = self.bins.get(t.tick - 1, {})
        inbox: list[Any] = list(self.initial) if t.tick == 0 else []
        for topic, count in self.wanted(t.manifest, t.tick - 1):
            got = b.get(topic, ())
            if len(got) < count:
                return None
            inbox.extend(got[:count])
        return nodes.canonical(inbox)

    def missing(self, t: Any) -> str:
        """What tick ``t.tick`` is still waiting for, as ``topic got/count`` (for the log)."""
        b = self.bins.get(t.tick - 1, {})
        miss = [
            f"{topic} {len(b.get(topic, ()))}/{c}"
            for topic, c in self.wanted(t.manifest, t.tick - 1)
            if len(b.get(topic, ())) < c
        ]
        return ", ".join(miss[:MISSING_SHOWN]) + (" ..." if len(miss) > MISSING_SHOWN else "")

    def prune(self, k: int) -> None:
        """Forget the data stamped before tick ``k``."""
        for st in [st for st in self.bins if st < k]:
            del self.bins[st]

    # -------------------------------------------------------------- realtime: what has arrived

    def arrived(self, k: int) -> list[Any]:
        """Tick ``k``'s inbox: everything published before tick ``k`` that is here (taken out)."""
        inbox: list[Any] = list(self.initial) if k == 0 else []
        for st in sorted(st for st in self.bins if st < k):
            for msgs in self.bins.pop(st).values():
                inbox.extend(msgs)
        return nodes.canonical(inbox)

    def rest(self) -> list[Any]:
        """Everything still here, whatever its stamp (an observer's look after the last tick)."""
        return nodes.canonical([msg for st in sorted(self.bins) for msgs in self.bins[st].values() for msg in msgs])


def _interest(template: str, patterns: tuple[str, ...]) -> Any:
    """:meth:`Inbox._type_interest` for a topic template and subscription patterns."""
    if "{robot_id}" not in template:
        return ALL_IDS if any(keys.matches(p, template) for p in patterns) else None
    chunks = template.split("/")
    if "{robot_id}" not in chunks:  # the id is part of a chunk: no shortcut
        return ALL_IDS
    j = chunks.index("{robot_id}")
    named: set[int] = set()
    for p in patterns:
        if keys.matches(p, template.format(robot_id=UNNAMED_ID)) or "**" in p:
            return ALL_IDS  # a wildcard over the id (or one this cannot read)
        pc = p.split("/")
        if len(pc) == len(chunks) and pc[j].isdigit() and keys.matches(p, template.format(robot_id=int(pc[j]))):
            named.add(int(pc[j]))  # robot ids are non-negative (fleet.wire.limits)
    return tuple(sorted(named)) or None
