"""Total decoding: what a decoded message may say in a run, and the causes of a drop.

The codec (:mod:`fleet.wire.messages`) checks that a payload *is* a message: version, type,
length, finite numbers. :func:`check` checks that it makes sense *in this run*: robot ids
within the fleet, ticks within the run's window, node ids of the run's nodes, manifests
whose records name real message types, robots and cells with sane counts, bounded
variable-length fields. It relies on the fields' names, a convention every message type
keeps (plug-ins' too): ``robot_id``, ``tick``, ``node``; manifests in ``manifest`` and
``counts``. A message that fails is dropped by the transport and counted under one of
:data:`CAUSES`. Which of them a message type has is worked out once per type (every sample
is checked: this is on every node's receiving path).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, NamedTuple

from fleet.wire import fast
from fleet.wire import messages as m
from fleet.wire.cellid import CELL_LIMIT, NO_CELL
from fleet.wire.runtime import EVERY

MAX_RECORDS = 1 << 16  # records of one variable-length field: a 1000-robot manifest holds ~3000
MAX_COUNT = 1 << 24  # messages one manifest record may promise: a run's whole total, with room
MAX_EVERY = 64  # EVERY records in one manifest: one per per-robot type and cell (a tick holds ~3); a
# node that waits for every robot's messages spreads each over the fleet, so they are bounded
MAX_PAYLOAD = 1 << 22  # bytes: a 1000-robot manifest is ~50 kB
TICK_SLACK = 1  # a tick field may be -1 (a node's final report) .. ticks + TICK_SLACK
MAX_CELL_ID = ((2 * CELL_LIMIT) << 16) | (2 * CELL_LIMIT)

# why a sample was dropped: the causes counted per node (nodes.json, the summary)
CAUSES = (
    "foreign key",  # not a key of this run
    "bad cell in the key",
    "not a put",
    "no message type for this topic",
    "undecodable",  # the codec refused it (length, version, type, a non-finite number)
    "sender does not match the key",
    "cell does not match the key",
    "bad stamp",  # the tick attachment is missing, malformed or outside the run
    "outside the run",  # a robot id, tick, node id or manifest record the run does not have
    "oversized",
    "not for tools",  # a tool asked for a topic that is not a control topic
    "unsigned",  # no valid signature of the run's secret: not from one of the run's processes
)


@dataclass(frozen=True)
class RunLimits:
    """The ids and ticks of one run: ``robots`` (ids 0..robots-1), ``ticks`` (0..ticks) and
    the node ids of its nodes."""

    robots: int
    ticks: int
    nodes: frozenset[int]

    def tick_ok(self, k: int) -> bool:
        return -1 <= k <= self.ticks + TICK_SLACK

    def robot_ok(self, i: int) -> bool:
        return 0 <= i < self.robots


_RECORD_KINDS: dict[int, tuple[bool, bool]] = {}  # type id -> (keyed by an id, by a node id)
# manifest records found good, per run: every tick's manifest lists every node's output, and
# most records are the same from one tick to the next (a node's tick of every robot checks
# them all); emptied beyond GOOD_MAX
_GOOD: dict[RunLimits, set[tuple[int, int, int, int]]] = {}
GOOD_MAX = 1 << 16
GOOD_RUNS_MAX = 16


def _record_kind(t: int) -> tuple[bool, bool] | None:
    """(keyed by an id, by a node id) of message type id ``t``; ``None``: no such type."""
    kind = _RECORD_KINDS.get(t)
    if kind is None:
        try:
            cls = m.type_by_id(t)
        except KeyError:
            return None
        kind = _RECORD_KINDS[t] = ("{" in cls.TOPIC, "node" in cls.__dataclass_fields__)
    return kind


def _kinds_table() -> bytes:
    """:func:`_record_kind` of every type id that fits the header's byte, as the compiled check
    reads it (0 no such type, 1 no id, 2 a robot id, 3 a node id); made again when a plug-in
    has registered a type since."""
    n = m.type_count()
    if _KINDS[0] != n:
        codes = []
        for t in range(256):
            kind = _record_kind(t)
            codes.append(0 if kind is None else 1 if not kind[0] else 3 if kind[1] else 2)
        _KINDS[:] = [n, bytes(codes)]
    return _KINDS[1]


_KINDS: list[Any] = [-1, b""]  # [registered types when made, the table]


def _record_ok(lim: RunLimits, rec: tuple[int, int, int, int]) -> bool:
    t, r, cell, count = rec
    kind = _record_kind(t)
    if kind is None:
        return False
    keyed, by_node = kind
    if keyed:
        if not (lim.nodes.__contains__(r) if by_node else lim.robot_ok(r) or r == EVERY):
            return False
    elif r != -1:
        return False
    if cell != NO_CELL and not 0 <= cell <= MAX_CELL_ID:
        return False
    return -MAX_COUNT <= count <= MAX_COUNT  # a record beside an EVERY one may say "fewer"


class _Plan(NamedTuple):
    """What :func:`check` looks at in a message type (worked out once per type)."""

    robot: bool
    tick: bool
    node: bool
    manifests: tuple[str, ...]
    hist: bool
    tuples: tuple[str, ...]  # the fields that may hold a tuple of records


_PLANS: dict[type, _Plan] = {}


def _plan(cls: type) -> _Plan:
    p = _PLANS.get(cls)
    if p is None:
        f = cls.__dataclass_fields__  # type: ignore[attr-defined]
        try:
            tail = m.layout_of(cls)[1]
            tuples: tuple[str, ...] = () if tail is None else (tail,)
        except KeyError:  # not a registered type: any field may hold one
            tuples = tuple(f)
        p = _Plan(
            "robot_id" in f,
            "tick" in f,
            "node" in f,
            tuple(n for n in ("manifest", "counts") if n in f),
            "latency_hist_ms" in f,
            tuples,
        )
        _PLANS[cls] = p
    return p


def check(msg: Any, lim: RunLimits) -> str | None:
    """``None`` if ``msg`` makes sense in the run, else what is wrong (one short line)."""
    p = _plan(type(msg))
    if p.robot and not lim.robot_ok(msg.robot_id):
        return f"robot id {msg.robot_id} (the fleet has 0..{lim.robots - 1})"
    if p.tick and not lim.tick_ok(msg.tick):
        return f"tick {msg.tick} (the run has 0..{lim.ticks})"
    if p.node and msg.node not in lim.nodes:
        return f"node id {msg.node}"
    for name in p.manifests:
        recs = getattr(msg, name)
        if recs is not None:
            if len(recs) > MAX_RECORDS:
                return f"{len(recs)} manifest records"
            # every record in one compiled pass: a lockstep tick's hundreds of records were a
            # set lookup each, in a process whose caches the others empty (lockstep 100: the
            # robots' CPU -6 %, README "Performance"); what it cannot read, and a bad record's
            # message, are the Python path's below
            if (
                type(recs) is tuple
                and fast.wire is not None
                and fast.wire.records_ok(recs, _kinds_table(), lim.robots, lim.nodes, MAX_CELL_ID, MAX_COUNT, MAX_EVERY)
            ):
                continue
            every = sum(1 for rec in recs if rec[1] == EVERY)
            if every > MAX_EVERY:
                return f"{every} EVERY manifest records"
            good = _GOOD.get(lim)
            if good is None or len(good) > GOOD_MAX:
                if len(_GOOD) >= GOOD_RUNS_MAX:  # a process checks for one run; tests make many
                    _GOOD.clear()
                good = _GOOD[lim] = set()
            if good.issuperset(recs):  # the common case, in one C loop
                continue
            for rec in sorted(set(recs).difference(good)):  # the few new ones (in C too)
                if not _record_ok(lim, rec):
                    return f"manifest record {rec}"
                good.add(rec)
    if p.hist and any(b < 0 or c < 0 for b, c in msg.latency_hist_ms):
        return "a negative latency bin or count"
    for name in p.tuples:
        value = getattr(msg, name)
        if isinstance(value, tuple) and len(value) > MAX_RECORDS:
            return f"{name} holds {len(value)} records"
    return None
