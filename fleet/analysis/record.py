"""A run's recorded states, tick by tick, as arrays (the input of every metric)."""

from __future__ import annotations

import dataclasses
import hashlib
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from fleet import plugins
from fleet.scenario import Scenario, ScenarioError
from fleet.wire import keys
from fleet.wire import messages as m

Observer = Callable[["Record", Any], bool]
_OBSERVERS: dict[type, Observer] = {}


def register_observer(cls: type, observe: Observer) -> None:
    """Let a vehicle kind's own message type fill the record: ``observe(rec, msg)`` writes
    its rows (into the shared arrays and :meth:`Record.channel`) and returns False to
    refuse a message whose tick or robot id lies outside the run."""
    if cls in _OBSERVERS:
        raise TypeError(f"{cls.__name__} has a record observer already")
    _OBSERVERS[cls] = observe


def recorded_patterns() -> tuple[str, ...]:
    """The topic patterns whose messages a record is made of (the core states, then the
    registered kinds' own)."""
    plugins.load()
    own = tuple(keys.pattern(cls.TOPIC) for cls in _OBSERVERS)
    return (keys.ROBOT_TRUTH, keys.ROBOT_TELEMETRY, keys.TARGET, keys.ROBOT_STATS, *own)


FLOATS_PER_ROBOT_TICK = 18  # truth 5, sim 5, cmd 4, est 3, fix age 1 (the arrays of Record.empty)


def _size(n_bytes: float) -> str:
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if n_bytes < 1024 or unit == "PiB":
            return f"{n_bytes:.3g} {unit}"
        n_bytes /= 1024
    return ""


def fits(s: Scenario, memory_bytes: float | None = None) -> None:
    """Raise :class:`ScenarioError` (one line) if the record of a run of ``s`` (every robot's
    state at every tick, in memory until the end) would take more than half of this machine's
    memory (or of ``memory_bytes``): a run that would die of it after starting."""
    if memory_bytes is None:
        try:
            memory_bytes = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
        except (ValueError, OSError, AttributeError):  # not POSIX: nothing to compare with
            return
    need = (s.ticks + 1) * s.run.robots * FLOATS_PER_ROBOT_TICK * 8
    if need > memory_bytes / 2:
        raise ScenarioError(
            f"run.duration_s = {s.run.duration_s:g} s with {s.run.robots} robots: the run's record would need "
            f"{_size(need)}, more than half of this machine's {_size(memory_bytes)}; shorten the run or use fewer robots"
        )


@dataclass
class Record:
    """truth[k, i] = (x, y, theta, v, w); sim[k, i] = (x_s, y_s, theta_s, v_s, w_s);
    cmd[k, i] = (v_c, w_c, sigma_v, sigma_w); est[k, i] = (x, y, theta); target[k] = (x, y, theta, v);
    fix_age[k, i] in seconds.
    Rows a robot never reported stay NaN (a crashed robot).

    The meaning is shared by every vehicle kind: ``truth`` is where the vehicle is, its
    heading (for a point agent, its velocity's direction) and speed; ``sim`` where its
    reference (the simulator, the virtual ideal agent) is. A kind's own quantities go in
    ``extra[name]`` (``(ticks + 1, robots, width)``, see :meth:`channel`).
    """

    s: Scenario
    truth: np.ndarray
    sim: np.ndarray
    cmd: np.ndarray
    est: np.ndarray
    target: np.ndarray
    stats: dict[int, m.RadioStats] = field(default_factory=dict)
    fix_age: np.ndarray | None = None  # (ticks + 1, robots): newest fix's age, -1 before the first
    extra: dict[str, np.ndarray] = field(default_factory=dict)

    def channel(self, name: str, width: int) -> np.ndarray:
        """The extra array ``name`` (``(ticks + 1, robots, width)``, NaN until written)."""
        a = self.extra.get(name)
        if a is None:
            a = self.extra[name] = np.full((*self.truth.shape[:2], width), np.nan)
        return a

    def in_run(self, tick: int, robot_id: int) -> bool:
        """True if a report of ``(tick, robot_id)`` fits the run."""
        return 0 <= tick < self.truth.shape[0] and 0 <= robot_id < self.truth.shape[1]

    @classmethod
    def empty(cls, s: Scenario, initial: list[tuple[float, float, float]], target0: m.TargetState) -> "Record":
        T, N = s.ticks + 1, s.run.robots
        fits(s)
        nan = lambda *shape: np.full(shape, np.nan)  # noqa: E731
        r = cls(s, nan(T, N, 5), nan(T, N, 5), nan(T, N, 4), nan(T, N, 3), nan(T, 4), fix_age=nan(T, N))
        for i, (x, y, th) in enumerate(initial):
            r.truth[0, i] = (x, y, th, 0.0, 0.0)
            r.sim[0, i] = (x, y, th, 0.0, 0.0)
            r.est[0, i] = (x, y, th)
        r.target[0] = (target0.x, target0.y, target0.theta, target0.v)
        return r

    def observe(self, msgs: list[m.Message]) -> int:
        """Record the states among ``msgs``; return how many were refused because their
        tick or robot id lies outside the run (only an impostor on the wire sends those)."""
        T, N = self.truth.shape[:2]
        refused = 0
        for msg in msgs:
            if isinstance(msg, m.Truth):
                if not (0 <= msg.tick < T and 0 <= msg.robot_id < N):
                    refused += 1
                    continue
                self.truth[msg.tick, msg.robot_id] = (msg.x, msg.y, msg.theta, msg.v, msg.w)
            elif isinstance(msg, m.Telemetry):
                k, i = msg.tick, msg.robot_id
                if not (0 <= k < T and 0 <= i < N):
                    refused += 1
                    continue
                self.sim[k, i] = (msg.sim_x, msg.sim_y, msg.sim_theta, msg.v_s, msg.w_s)
                self.cmd[k, i] = (msg.v_c, msg.w_c, msg.sigma_v, msg.sigma_w)
                self.est[k, i] = (msg.est_x, msg.est_y, msg.est_theta)
                if self.fix_age is not None:
                    self.fix_age[k, i] = msg.fix_age_s
            elif isinstance(msg, m.TargetState):
                if not 0 <= msg.tick < T:
                    refused += 1
                    continue
                self.target[msg.tick] = (msg.x, msg.y, msg.theta, msg.v)
            elif isinstance(msg, m.RadioStats):
                if not (0 <= msg.robot_id < N and -1 <= msg.tick < T):
                    refused += 1
                    continue
                self.stats[msg.robot_id] = newest_stats(self.stats.get(msg.robot_id), msg)
            else:
                own = _OBSERVERS.get(type(msg))
                if own is not None and not own(self, msg):
                    refused += 1
        return refused

    def truncated(self, ticks: int) -> "Record":
        """The record of the first ``ticks`` ticks (an interrupted run), the scenario's
        duration shortened to match; every array, fix ages included, cut alike."""
        if ticks >= self.s.ticks:
            return self
        # not validated again: a run stopped before tick 1 lasted 0 s; the faults it did not
        # reach are gone (a schedule past the run's end is refused)
        end_s = ticks * self.s.run.tick_s
        s = dataclasses.replace(
            self.s,
            run=dataclasses.replace(self.s.run, duration_s=end_s),
            faults=tuple(f for f in self.s.faults if round(f.start_s / self.s.run.tick_s) < ticks),
        )
        n = ticks + 1
        cut = lambda a: None if a is None else a[:n].copy()  # noqa: E731
        return Record(
            s,
            cut(self.truth),
            cut(self.sim),
            cut(self.cmd),
            cut(self.est),
            cut(self.target),
            dict(self.stats),
            cut(self.fix_age),
            {k: cut(a) for k, a in self.extra.items()},
        )

    def sha256(self) -> str:
        """SHA-256 over every robot's true state at every tick (little-endian float64)."""
        return hashlib.sha256(np.ascontiguousarray(self.truth, dtype="<f8").tobytes()).hexdigest()


def newest_stats(old: m.RadioStats | None, new: m.RadioStats) -> m.RadioStats:
    """The radio counters to keep of two reports of one robot: the final one (tick -1,
    cumulative over the whole run) wins, else the later one."""
    if old is None or new.tick < 0 or (old.tick >= 0 and new.tick > old.tick):
        return new
    return old
