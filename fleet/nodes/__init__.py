"""Nodes: the registry of node kinds, and the canonical message order every transport
delivers in.

A node is any object with ``name``, ``kind``, ``subscriptions`` (topic patterns),
``tick(k, inbox) -> messages`` and ``finish() -> messages``. A node kind (robot, target,
positioning service, recorder, or a plug-in's vehicle) registers a :class:`Kind` with
:func:`register` when its module is imported (:mod:`fleet.plugins` imports them); the
runtimes only ever call :func:`build`, :func:`fleet_specs`, :func:`node_id` and
:func:`node_name`, and never name a kind.

Every node of a run has a *node id*, stable whatever subset of the fleet a host runs:
``Kind.node_id0 + index`` (0 the target, 1 the positioning service, ``2 + i`` robot ``i``,
-1 the recorder). Per-node runtime topics (``clock/done/<node id>``) carry it.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from fleet import plugins, scenario
from fleet.scenario import Scenario
from fleet.wire import messages as m

MAX_INDEX = 1 << 20  # node ids of a kind with many instances: node_id0 .. node_id0 + MAX_INDEX - 1


class Node(Protocol):
    name: str
    kind: str
    subscriptions: tuple[str, ...]

    def tick(self, k: int, inbox: list[m.Message]) -> list[m.Message]: ...

    def finish(self) -> list[m.Message]: ...


@dataclass(frozen=True)
class RunContext:
    """What a node of a multi-process run may need beyond the scenario and seed: its run
    directory, the run id and the run's ``run.json`` (clock, rate, viewer options)."""

    run_dir: Path
    run_id: str
    config: dict[str, Any]


@dataclass(frozen=True)
class Tool:
    """A live command of a running fleet (``fleet <name> ...``) that sends one control
    message. ``add_arguments(parser)`` adds the tool's own arguments (the command line adds
    ``--at-s``, ``--run-dir``, ``--connect``, ``--run``); ``message(args)`` builds the control
    message and ``describe(args)`` says in a few words what it asks for."""

    name: str
    help: str
    add_arguments: Callable[[argparse.ArgumentParser], None]
    message: Callable[[argparse.Namespace], Any]
    describe: Callable[[argparse.Namespace], str]


@dataclass(frozen=True)
class Kind:
    """A node kind.

    ``build(s, seed, index, ctx)`` makes a node (``ctx`` is ``None`` in-process);
    ``count(s)`` is how many a run of ``s`` has (0: only on request, like the recorder);
    ``order`` places the kind in tick order; ``many``: instances are named ``kind/index``;
    ``vehicle``: its instances are the fleet's vehicles (counted as robots in summaries,
    split across hosts by ``--robot-ids``, index = robot id);
    ``in_barrier``: the lockstep clock waits for it; ``exit_timeout_s``: how long its
    process may take to exit at the end; ``initial(s)``: messages every node hears before
    tick 0; ``outlines(s)``: line strips the arena view draws, by entity name (a path,
    the cameras' tiles).

    A vehicle kind runs when the scenario's ``run.vehicle`` names it (its ``count`` is
    then ``run.robots``, else 0); ``start(s, seed)`` gives its vehicles' starting poses
    ``(x, y, heading)`` (the record's tick 0) and ``facts(s, seed, i)`` what the recording
    keeps of vehicle ``i`` besides (its drawn unknown parameters, say).
    """

    name: str
    build: Callable[[Scenario, int, int, RunContext | None], Node]
    count: Callable[[Scenario], int]
    node_id0: int
    order: int
    many: bool = False
    vehicle: bool = False
    in_barrier: bool = True
    exit_timeout_s: float = 5.0
    process_faults: bool = False
    initial: Callable[[Scenario], list[Any]] | None = None
    outlines: Callable[[Scenario], dict[str, list[list[tuple[float, float]]]]] | None = None
    tools: tuple[Tool, ...] = ()
    start: Callable[[Scenario, int], list[tuple[float, float, float]]] | None = None
    facts: Callable[[Scenario, int, int], dict[str, Any]] | None = None


_KINDS: dict[str, Kind] = {}


class UnknownKind(KeyError):
    """A node kind no installed plug-in registered."""


def register(kind: Kind) -> Kind:
    """Add a node kind (its name and node ids must be new)."""
    if kind.name in _KINDS:
        raise TypeError(f"node kind '{kind.name}' registered twice")
    for other in _KINDS.values():
        if _ids_overlap(kind, other):
            raise TypeError(f"node kinds '{kind.name}' and '{other.name}' share node ids")
    if kind.vehicle:
        if kind.start is None:
            raise TypeError(f"vehicle kind '{kind.name}' needs start(s, seed)")
        scenario.register_vehicle(kind.name)
    _KINDS[kind.name] = kind
    return kind


def vehicle_count(name: str) -> Callable[[Scenario], int]:
    """``count`` of a vehicle kind: ``run.robots`` when the scenario's vehicle is ``name``."""
    return lambda s: s.run.robots if s.run.vehicle == name else 0


def register_vehicle(
    name: str,
    node: Callable[[Scenario, int, int], Node],
    node_id0: int,
    order: int,
    start: Callable[[Scenario, int], list[tuple[float, float, float]]],
    facts: Callable[[Scenario, int, int], dict[str, object]],
) -> None:
    """Register a plug-in vehicle kind: ``node(s, index, seed)`` builds vehicle ``index``; it
    runs as many instances as ``run.robots`` when ``run.vehicle`` names it."""
    register(
        Kind(
            name,
            build=lambda s, seed, index, ctx: node(s, index, seed),
            count=vehicle_count(name),
            node_id0=node_id0,
            order=order,
            many=True,
            vehicle=True,
            start=start,
            facts=facts,
        )
    )


def vehicle(s: Scenario) -> Kind:
    """The kind of the scenario's vehicles (``run.vehicle``)."""
    return kind(s.run.vehicle)


def initial_poses(s: Scenario, seed: int) -> list[tuple[float, float, float]]:
    """The starting pose ``(x, y, heading)`` of every vehicle of a run."""
    start = vehicle(s).start
    assert start is not None  # register() refuses a vehicle kind without one
    return start(s, seed)


def vehicle_facts(s: Scenario, seed: int, i: int) -> dict[str, Any]:
    """What the recording keeps of vehicle ``i`` (its kind's ``facts``; none by default)."""
    facts = vehicle(s).facts
    return {} if facts is None else facts(s, seed, i)


def _ids_overlap(a: Kind, b: Kind) -> bool:
    ra = range(a.node_id0, a.node_id0 + (MAX_INDEX if a.many else 1))
    rb = range(b.node_id0, b.node_id0 + (MAX_INDEX if b.many else 1))
    return ra.start < rb.stop and rb.start < ra.stop


def kinds() -> list[Kind]:
    """Every registered kind, in tick order."""
    plugins.load()
    return sorted(_KINDS.values(), key=lambda k: (k.order, k.name))


def is_service(k: Any) -> bool:
    """A node the lockstep clock waits for that is not a vehicle: the testbed's shared hardware
    (the positioning service, the target). ``k``: a :class:`Kind`, or anything with its
    ``in_barrier`` and ``vehicle`` (a launcher's child)."""
    return bool(k.in_barrier and not k.vehicle)


def kind(name: str) -> Kind:
    plugins.load()
    try:
        return _KINDS[name]
    except KeyError:
        raise UnknownKind(f"unknown node kind '{name}' (registered: {', '.join(sorted(_KINDS))})") from None


def build(kind_name: str, s: Scenario, seed: int, index: int = 0, ctx: RunContext | None = None) -> Node:
    return kind(kind_name).build(s, seed, index, ctx)


def fleet_specs(s: Scenario) -> list[tuple[str, int]]:
    """The (kind, index) of every node of a run, in tick order."""
    return [(k.name, i) for k in kinds() for i in range(k.count(s))]


def node_id(kind_name: str, index: int = 0) -> int:
    """The node id of a node kind and index."""
    k = kind(kind_name)
    if not 0 <= index < (MAX_INDEX if k.many else 1):
        raise ValueError(f"no node {kind_name} {index}")
    return k.node_id0 + index


def node_name(nid: int) -> str:
    """The node's name (``robot/3``, ``target``, ...), as its ``name`` attribute says;
    ``KeyError`` for an id no kind has."""
    for k in kinds():
        if k.many and k.node_id0 <= nid < k.node_id0 + MAX_INDEX:
            return f"{k.name}/{nid - k.node_id0}"
        if not k.many and nid == k.node_id0:
            return k.name
    raise KeyError(nid)


def kind_of(nid: int) -> Kind:
    """The kind a node id belongs to (``KeyError`` if none)."""
    return kind(node_name(nid).split("/")[0])


def initial_inbox(s: Scenario) -> list[m.Message]:
    """What every node hears before tick 0 (e.g. the target's initial state)."""
    return [msg for k in kinds() if k.initial is not None for msg in k.initial(s)]


def outlines(s: Scenario) -> dict[str, list[list[tuple[float, float]]]]:
    """Every kind's outlines for the arena view, by entity name."""
    return {name: strips for k in kinds() if k.outlines is not None for name, strips in k.outlines(s).items()}


def _order(msg: Any) -> tuple[int, int, int]:
    return (msg.TYPE, getattr(msg, "robot_id", -1), getattr(msg, "tick", 0))


def canonical(inbox: list[m.Message]) -> list[m.Message]:
    """The order a node sees its inbox in, whatever order the transport delivered."""
    return sorted(inbox, key=_order)
