"""Which radio links delivered: the recorder replays the receiving robots' decisions.

The radio decides on the receiving side, inside each robot (:mod:`fleet.sim.radio`); the
recorder hears only the simulator states that were sent. Its decisions are counter-based
(a hash of seed, link and message), so :class:`LinkReplay` takes the same decisions again
from the same inputs and draws the links that delivered, with counters equal to the
robots' own.
"""

from __future__ import annotations

import math

import numpy as np

from fleet.scenario import Scenario, faults
from fleet.sim import cells, radio
from fleet.wire import messages as m


class LinkReplay:
    """Replays the receiving robots' radio decisions to know which links delivered, and
    their listening areas (:mod:`fleet.sim.cells`) as :class:`fleet.nodes.robot.RobotNode` moves them,
    so that its counters are the robots' own."""

    def __init__(self, s: Scenario, seed: int):
        r = s.radio
        self.p = radio.RadioParams.of(r)
        self.seed = seed
        self.bad: dict[tuple[int, int], bool] = {}
        n = s.run.robots
        self.totals = np.zeros((n, 4), dtype=np.int64)  # per receiver: heard, delivered, dropped_range, dropped_loss
        self.cell_m, self.margin_m = r.cell_m, r.cell_margin_m
        self.areas: dict[int, cells.Area] = {}  # receiver -> its area for the states published now
        self.faults = faults.schedule(s)

    def follow(self, recv: dict[int, tuple[float, float]]) -> None:
        """End of a tick: every receiver's area for the next tick's states (``recv``: the
        true positions; first call: the initial poses)."""
        if self.cell_m > 0:
            for i, (x, y) in recv.items():
                self.areas[i] = cells.follow(self.areas.get(i), x, y, self.p.range_m, self.margin_m, self.cell_m)

    def hear(self, sims: list[m.SimState], recv: dict[int, tuple[float, float]]) -> tuple[list[tuple[int, int]], np.ndarray]:
        """Delivered (src, dst) pairs of one radio period and its (heard, delivered, range, loss) counts.

        The range gate is evaluated in numpy; pairs within 1e-9 of the range are re-checked
        with ``math.hypot`` exactly as the receiving robot computes it.
        """
        counts = np.zeros(4, dtype=np.int64)
        if not sims or not recv:
            return [], counts
        p = self.p
        rid = np.array(sorted(recv), dtype=np.int64)
        rxy = np.array([recv[int(i)] for i in rid])
        src = np.array([x.robot_id for x in sims], dtype=np.int64)
        exy = np.array([(x.emu_x, x.emu_y) for x in sims])
        d = np.hypot(exy[:, None, 0] - rxy[None, :, 0], exy[:, None, 1] - rxy[None, :, 1])
        other = src[:, None] != rid[None, :]
        if self.areas:  # a state from outside a receiver's area never reaches it
            index: dict[cells.Cell, int] = {}
            of = [index.setdefault(cells.cell_of(x.emu_x, x.emu_y, self.cell_m), len(index)) for x in sims]
            held = np.array(  # receiver x cell (an area of None cells: every cell)
                [[(cs := self.areas[int(i)].cells) is None or c in cs for c in index] for i in rid], dtype=bool
            )
            other &= held[:, of].T
        if self.faults.faults:  # sent during a partition or link fault: never reaches the receiver
            other &= ~np.array([[self.faults.blocked(x.robot_id, int(i), x.tick - 1) for i in rid] for x in sims], dtype=bool)
        inr = (d <= p.range_m) & other
        for a, b in np.argwhere(other & (np.abs(d - p.range_m) <= 1e-9 * max(1.0, p.range_m))):
            d[a, b] = math.hypot(sims[a].emu_x - rxy[b, 0], sims[a].emu_y - rxy[b, 1])
            inr[a, b] = d[a, b] <= p.range_m
        heard = other.sum(axis=0)
        dropped_range = heard - inr.sum(axis=0)
        delivered: list[tuple[int, int]] = []
        lost = np.zeros(len(rid), dtype=np.int64)
        pairs = np.argwhere(inr)
        if p.loss <= 0.0 and not any(ln.loss > 0.0 for ln in p.links):
            delivered = [(int(src[a]), int(rid[b])) for a, b in pairs]  # no loss: the decision is certain
        else:
            for a, b in pairs:
                s_, r_ = int(src[a]), int(rid[b])
                v = radio.decide(p, self.seed, s_, r_, sims[a].tick, float(d[a, b]), self.bad.get((s_, r_), False))
                self.bad[(s_, r_)] = v.bad
                if v.delivered:
                    delivered.append((s_, r_))
                else:
                    lost[b] += 1
        got = heard - dropped_range - lost
        self.totals[rid] += np.stack([heard, got, dropped_range, lost], axis=1)
        counts[:] = (heard.sum(), got.sum(), dropped_range.sum(), lost.sum())
        return delivered, counts

    def impair(self, msg: m.Impair) -> None:
        self.p = self.p.updated(msg)
