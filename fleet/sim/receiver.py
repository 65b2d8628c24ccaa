"""The emulated radio's receiving side of one vehicle: listening area, range gate, loss,
latency, counters.

A broadcast (any message with ``robot_id``, ``tick`` and the sender's true position
``emu_x``, ``emu_y``) is *heard* when it comes from a cell of the receiver's listening
area (:mod:`fleet.sim.cells`; the area in force when it was published), then decided by
:func:`fleet.sim.radio.decide` (a pure function of seed, link, sequence number and
distance) and, if delivered, held until its latency has passed. The same decisions in
every transport make the in-process and the Zenoh runs identical.
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Callable
from typing import Any

from fleet.sim import cells, radio
from fleet.wire import messages as m

# listening areas remembered, by the tick of the states they are for: a state published in
# tick j is heard at tick j + 1 against the area of j, and the host holds those of k and k + 1;
# one more is slack
AREA_KEEP_TICKS = 4


class Receiver:
    """The receiving radio of vehicle ``me`` starting at ``(x, y)`` at tick ``boot_tick``:
    ``spec`` is the scenario's ``[radio]`` table, ``tick_s`` the run's tick."""

    def __init__(self, spec: Any, tick_s: float, me: int, seed: int, x: float, y: float, boot_tick: int = 0):
        self.spec, self.tick_s, self.me, self.seed = spec, tick_s, me, seed
        self.params = radio.RadioParams.of(spec)
        self.link_bad: dict[int, bool] = {}
        self.pending: list[tuple[int, int, int, Any]] = []  # (due tick, src, seq, msg)
        self.counts = dict(sent=0, heard=0, delivered=0, dropped_range=0, dropped_loss=0, dropped_fault=0, forgotten=0)
        self.latency_hist: dict[int, int] = {}
        rs = spec
        self.area = cells.area(x, y, rs.range_m, rs.cell_margin_m, rs.cell_m) if rs.cell_m > 0 else None
        self._listen: dict[int, frozenset[cells.Cell] | None] | None = (
            {boot_tick: self.area.cells} if self.area is not None else None
        )

    def area_for(self, published_tick: int) -> frozenset[cells.Cell] | None:
        """The cells whose broadcasts published during that tick this vehicle hears
        (``None``: every cell, or a tick it no longer remembers). A tick it skipped (a process
        that hung) has the area of the newest tick before it: it has not moved since."""
        if self._listen is None:
            return None
        if published_tick in self._listen:
            return self._listen[published_tick]
        older = [k for k in self._listen if k < published_tick]
        return self._listen[max(older)] if older else None

    def follow(self, k: int, x: float, y: float) -> None:
        """End of tick ``k`` at ``(x, y)``: the area for the broadcasts of tick ``k + 1``."""
        if self._listen is None or self.area is None:
            return
        rs = self.spec
        if k not in self._listen and any(j < k for j in self._listen):
            self._listen[k] = self.area_for(k)  # tick k followed skipped ones: keep the area they had past the pruning
        self.area = cells.follow(self.area, x, y, self.params.range_m, rs.cell_margin_m, rs.cell_m)
        self._listen[k + 1] = self.area.cells
        for old in [j for j in self._listen if j <= k + 1 - AREA_KEEP_TICKS]:
            del self._listen[old]

    def hear(self, k: int, msg: Any, x: float, y: float, blocked: Callable[[int, int, int], bool] | None = None) -> None:
        """A broadcast reached the antenna at tick ``k``; the receiver is at ``(x, y)``.
        ``blocked(src, dst, sent_tick)``: a fault schedule's verdict on the link (a
        partition, a link down), counted as ``dropped_fault``."""
        if msg.robot_id == self.me:
            return
        if self._listen is not None:  # outside the area: never reaches this receiver
            area = self._listen.get(msg.tick - 1)  # msg.tick: the tick after its publication
            if area is not None and cells.cell_of(msg.emu_x, msg.emu_y, self.spec.cell_m) not in area:
                return
        if blocked is not None and blocked(msg.robot_id, self.me, msg.tick - 1):  # sent during the fault
            self.counts["dropped_fault"] += 1
            return
        self.counts["heard"] += 1
        d = math.hypot(msg.emu_x - x, msg.emu_y - y)
        if d > self.params.range_m:  # radio.decide's first verdict, without the call: most of what a robot hears
            self.counts["dropped_range"] += 1
            return
        bad = self.link_bad.get(msg.robot_id, False)
        verdict = radio.decide(self.params, self.seed, msg.robot_id, self.me, msg.tick, d, bad)
        self.link_bad[msg.robot_id] = verdict.bad
        if not verdict.delivered:
            self.counts["dropped_" + verdict.cause] += 1
            return
        delay = int(math.ceil(verdict.latency_s / self.tick_s - 1e-9))
        heapq.heappush(self.pending, (k + delay, msg.robot_id, msg.tick, msg))
        b = int(round(verdict.latency_s * 1e3))
        self.latency_hist[b] = self.latency_hist.get(b, 0) + 1

    def due(self, k: int) -> list[Any]:
        """The broadcasts whose latency has passed by tick ``k``, in (due, sender, tick) order."""
        out = []
        while self.pending and self.pending[0][0] <= k:
            out.append(heapq.heappop(self.pending)[3])
        self.counts["delivered"] += len(out)
        return out

    def impair(self, change: m.Impair | m.LinkImpair) -> None:
        """A live change of the whole radio (``Impair``) or of one link (``LinkImpair``)."""
        if isinstance(change, m.LinkImpair):
            self.params = self.params.with_link(change.a, change.b, change.loss, change.latency_ms)
        else:
            self.params = self.params.updated(change)

    def stats(self, tick: int) -> m.RadioStats:
        c = self.counts
        return m.RadioStats(
            self.me,
            tick,
            c["sent"],
            c["heard"],
            c["delivered"],
            c["dropped_range"],
            c["dropped_loss"],
            c["dropped_fault"],
            c["forgotten"],
            tuple(sorted(self.latency_hist.items())),
        )
