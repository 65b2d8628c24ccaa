"""Node kinds and the canonical message order every transport delivers in.

A node is any object with ``name``, ``kind``, ``subscriptions`` (topic patterns),
``tick(k, inbox) -> messages`` and ``finish() -> messages``. New vehicle kinds register a
factory in :data:`KINDS`; the runtimes only ever call :func:`build`.
"""

from __future__ import annotations

from typing import Any, Callable, Protocol

from fleet import messages as m
from fleet.scenario import Scenario


class Node(Protocol):
    name: str
    kind: str
    subscriptions: tuple[str, ...]

    def tick(self, k: int, inbox: list[m.Message]) -> list[m.Message]: ...

    def finish(self) -> list[m.Message]: ...


def _robot(s: Scenario, seed: int, index: int) -> Node:
    from fleet.robot import RobotNode

    return RobotNode(s, index, seed)


def _target(s: Scenario, seed: int, index: int) -> Node:
    from target.node import TargetNode

    return TargetNode(s, seed)


def _positioning(s: Scenario, seed: int, index: int) -> Node:
    from positioning.service import PositioningNode

    return PositioningNode(s, seed)


KINDS: dict[str, Callable[[Scenario, int, int], Node]] = {
    "robot": _robot,
    "target": _target,
    "positioning": _positioning,
}


def build(kind: str, s: Scenario, seed: int, index: int = 0) -> Node:
    return KINDS[kind](s, seed, index)


def fleet_specs(s: Scenario, robot_ids: list[int] | None = None) -> list[tuple[str, int]]:
    """The (kind, index) of every node of a run, in tick order."""
    ids = range(s.run.robots) if robot_ids is None else robot_ids
    return [("target", 0), ("positioning", 0)] + [("robot", i) for i in ids]


def initial_inbox(s: Scenario) -> list[m.Message]:
    """What every node hears before tick 0: the target's initial state."""
    from target.node import TargetNode

    return [TargetNode(s).initial()]


def _order(msg: Any) -> tuple[int, int, int]:
    return (msg.TYPE, getattr(msg, "robot_id", -1), getattr(msg, "tick", 0))


def canonical(inbox: list[m.Message]) -> list[m.Message]:
    """The order a node sees its inbox in, whatever order the transport delivered."""
    return sorted(inbox, key=_order)
