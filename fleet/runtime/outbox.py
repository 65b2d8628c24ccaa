"""What one node process says: a tick's messages, their manifest, and the ``Done`` reports.

:class:`Outbox` publishes a tick's messages stamped with the tick, counts them per
``(message type, robot id, cell id)`` for the tick's manifest (:mod:`fleet.wire.runtime`), keeps
the run's totals per ``(type, robot id)``, and sends the node's ``Done`` (an observer, outside
the lockstep barrier, sends none). A tick's messages and its ``Done`` are made ready first and
then sent back to back: Zenoh's thread, woken by the first, finds the others queued and writes
them to the socket together.
"""

from __future__ import annotations

from collections import Counter
from typing import Any

from fleet.wire.cellid import NO_CELL, cell_id
from fleet.wire.runtime import Done, Manifest, manifest_entry


class Outbox:
    """One node's publishing side; see the module docstring."""

    def __init__(self, bus: Any, nid: int, *, observer: bool):
        self.bus, self.nid, self.observer = bus, nid, observer
        self.totals: Counter[tuple[int, int]] = Counter()  # (type, robot id) -> messages sent in the run

    def send(self, msgs: list[Any], k: int, done: bool = False) -> Manifest:
        """Publish a tick's outputs stamped ``k``, and with ``done`` then ``Done(k)`` with their
        manifest (nothing from an observer); return the manifest. All are made ready first
        and sent back to back (:meth:`fleet.runtime.transport.Bus.prepare`)."""
        c: Counter[tuple[int, int, int]] = Counter()
        ready = []
        for msg in msgs:
            out = self.bus.prepare(msg, k)
            ready.append(out)
            c[(*manifest_entry(msg), NO_CELL if out.cell is None else cell_id(out.cell))] += 1
        for e, n in c.items():
            self.totals[e[:2]] += n
        manifest = tuple((t, r, cell, n) for (t, r, cell), n in sorted(c.items()))
        if done and not self.observer:
            ready.append(self.bus.prepare(Done(self.nid, k, False, manifest), k))
        for out in ready:
            self.bus.put(out)
        return manifest

    def done_final(self, k: int) -> None:
        """The final ``Done``, with the node's totals over the whole run (for the collector;
        nothing from an observer)."""
        if not self.observer:
            totals = tuple((t, r, NO_CELL, n) for (t, r), n in sorted(self.totals.items()))
            self.bus.publish(Done(self.nid, k, True, totals), k)
