"""The two clocks of the multi-process runtime, free of any transport.

:class:`Lockstep` is the coordinator's barrier bookkeeping: it is told which nodes reported
``Done(k)`` and which died, and answers with the messages to publish (forwarded control
messages, then ``Tick(k + 1, manifest)``). Control messages from tools (``fleet impair``) are
queued and forwarded at the next tick, or at the tick of their requested sim time; they go
out stamped ``k - 1`` and listed in tick ``k``'s manifest, so every subscriber receives them
with the data of tick ``k - 1``, at the same tick, as :func:`fleet.runtime.inproc.run` delivers its
``inject`` messages.

:class:`Realtime` maps ticks to wall-clock times from a shared epoch and keeps a process's
deadline statistics.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from fleet.sim.cells import NO_CELL
from fleet.wire import messages as m
from fleet.wire.runtime import Done, Manifest, Tick, manifest_entry, merge


@dataclass(frozen=True)
class Step:
    """What the coordinator publishes next: ``controls`` (stamped ``tick.tick - 1``), then ``tick``."""

    controls: tuple[m.Message, ...]
    tick: Tick


@dataclass
class Lockstep:
    """Barrier of a lockstep run of ``ticks`` ticks over the nodes ``members`` (node ids).

    Call :meth:`start` once, then :meth:`on_done` / :meth:`drop` as reports arrive and
    nodes die; each returns the next :class:`Step` when tick ``k`` is complete, else None.
    After the last tick the step's tick is ``final``; its number is the count of ticks
    completed. :meth:`stop` ends the run after the tick in flight, :meth:`cut` at once.
    """

    ticks: int
    members: set[int]
    tick_s: float
    k: int = -1  # the tick in flight
    done: dict[int, Manifest] = field(default_factory=dict)
    queued: list[tuple[float, m.Message]] = field(default_factory=list)  # (at sim time s, msg)
    forwarded: list[tuple[int, m.Message]] = field(default_factory=list)  # (tick applied, msg)
    finished: bool = False
    stopping: bool = False
    published: int = 0  # messages the nodes reported publishing, all ticks

    def request(self, msg: m.Message, at_s: float | None = None) -> None:
        """Forward a control message at the next tick, or at the first tick >= ``at_s``."""
        self.queued.append((-math.inf if at_s is None else at_s, msg))

    def _step(self, k: int, manifest: Manifest, final: bool = False) -> Step:
        controls: list[m.Message] = []
        if not final:
            t_s = k * self.tick_s
            due = [q for q in self.queued if q[0] <= t_s + 1e-9]
            self.queued = [q for q in self.queued if q[0] > t_s + 1e-9]
            controls = [msg for _, msg in due]
            self.forwarded.extend((k, msg) for msg in controls)
            extra: dict[tuple[int, int], int] = {}
            for msg in controls:
                e = manifest_entry(msg)
                extra[e] = extra.get(e, 0) + 1
            if extra:  # most ticks forward nothing: the nodes' manifest as it is
                manifest = merge([manifest, tuple((t, r, NO_CELL, c) for (t, r), c in extra.items())])
        self.k = k
        self.done = {}
        if final:
            self.finished = True
        return Step(tuple(controls), Tick(k, final, 0.0, 1.0, manifest))

    def start(self) -> Step:
        return self._step(0, (), final=self.ticks == 0)

    def complete(self) -> bool:
        # done only ever holds members (on_done, drop): the sizes first, at every Done of a tick
        return len(self.done) >= len(self.members) and self.members.issubset(self.done)

    def _advance(self) -> Step | None:
        if self.finished or not self.complete():
            return None
        manifest = merge(self.done.values())
        self.published += sum(c for *_, c in manifest)
        k = self.k + 1
        return self._step(k, manifest, final=k >= self.ticks or self.stopping)

    def on_done(self, d: Done) -> Step | None:
        if d.final or d.tick != self.k or d.node not in self.members:
            return None
        self.done[d.node] = d.counts
        return self._advance()

    def drop(self, nid: int) -> Step | None:
        """A node died: the barrier stops waiting for it (what it sent this tick is ignored)."""
        self.members.discard(nid)
        self.done.pop(nid, None)
        return self._advance()

    def stop(self) -> Step | None:
        """End the run after the tick in flight (the final step comes when it completes)."""
        if self.finished:
            return None
        self.stopping = True
        return self._advance()

    def cut(self) -> Step | None:
        """End the run now; the tick in flight does not count."""
        if self.finished:
            return None
        return self._step(max(self.k, 0), (), final=True)

    @property
    def completed(self) -> int:
        """Ticks every live node has finished (the final tick's number, once finished)."""
        return max(self.k, 0)


@dataclass
class Realtime:
    """Tick ``k`` is due at ``epoch_s + k * tick_s / rate`` (wall clock, ``time.time``)."""

    epoch_s: float
    tick_s: float
    rate: float = 1.0
    misses: int = 0
    max_late_s: float = 0.0

    @property
    def period_s(self) -> float:
        return self.tick_s / self.rate

    def due(self, k: int) -> float:
        return self.epoch_s + k * self.period_s

    def tick_at(self, wall_s: float) -> int:
        """The tick due at wall time ``wall_s`` (-1 before the epoch)."""
        return math.floor((wall_s - self.epoch_s) / self.period_s) if wall_s >= self.epoch_s else -1

    def ended(self, k: int, wall_s: float) -> None:
        """Tick ``k`` ended at ``wall_s``: a miss if that is after tick ``k + 1`` was due."""
        late = wall_s - self.due(k + 1)
        if late > 0:
            self.misses += 1
            self.max_late_s = max(self.max_late_s, late)
