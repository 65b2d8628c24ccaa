"""How a run went (:class:`Outcome`): filled by the launcher and its clock drivers, read by
the supervision and the summary."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any


@dataclass
class Outcome:
    """How a run went, for its summary: filled by the launcher and the clocks."""

    t_launch: float  # time.monotonic() when the launcher was set up
    age_at_launch: float  # the command line's own start-up before that
    t_first: float | None = None  # tick 0 (monotonic)
    t_end: float | None = None  # the final tick (monotonic)
    cpu_first: float | None = None  # launcher CPU time at tick 0
    completed: int = 0  # ticks every live node finished
    forwarded: list[tuple[int, Any]] = field(default_factory=list)  # (tick, control message) forwarded from tools
    stalled: bool = False  # ended by an error (a late start, a stalled lockstep tick): exit code 1
    truth_lag_max_s: float = 0.0  # realtime: the most the slowest running vehicle's newest truth heard trailed the clock
