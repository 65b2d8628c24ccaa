"""The launcher's supervision of a run's nodes (:class:`Supervisor`).

Presence comes from the nodes' liveliness tokens; a node is *ready* when its token appears.
A node has *crashed* when its process exits with an error code before its final ``Done``,
when its token vanishes and its process hangs on, or (a remote node, run by a connecting
side on another host: :mod:`fleet.runtime.multihost`) when its token is gone without a final
``Done``. The first SIGINT/SIGTERM asks the run to stop, the second kills the children
(:class:`fleet.runtime.children.Signals`).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from fleet.runtime import multihost
from fleet.runtime.children import Child, Signals, say
from fleet.runtime.outcome import Outcome
from fleet.runtime.transport import Presence

STARTUP_S_PER_NODE = 3.0  # allowed start-up time per node (Python + numpy + scipy imports)
STARTUP_BASE_S = 30.0  # plus this much for the whole fleet
HUNG_S = 10.0  # a node whose token vanished but whose process lives on this long has crashed
SUPERVISE_S = 0.2  # how often the children's exit codes and tokens are checked
READY_POLL_S = 0.1  # start-up: how long one look at the bus waits (then the deadlines are checked)


class Supervisor:
    """The run's children (``children``, also by name and by node id) and the signals
    that stop the run: who is up, who finished, who crashed."""

    def __init__(self, children: list[Child], remote_ids: list[int], wait_s: float | None):
        """``remote_ids``: the robots run on other hosts; ``wait_s``: how long to wait for
        them to connect (None: :data:`fleet.runtime.multihost.REMOTE_WAIT_S`)."""
        self.children = children
        self.by_name = {c.name: c for c in children}
        self.by_nid = {c.nid: c for c in children}
        self.remote_ids = remote_ids
        self.wait_s = wait_s
        self.signals = Signals(lambda: self.children)

    # -------------------------------------------------------------- what the bus says

    def on_final(self, nid: int) -> None:
        """Node ``nid`` sent its final ``Done``: it has finished."""
        c = self.by_nid.get(nid)
        if c is not None:
            c.finished = True

    def on_presence(self, item: Presence) -> Child | None:
        """A liveliness token appeared (the node is ready) or vanished; the child the
        barrier stops waiting for (its token vanished before it finished), else None."""
        c = self.by_name.get(item.name)
        if c is None:
            return None
        c.present = item.alive
        if item.alive:
            c.ready = True
        elif not c.finished and not c.crashed and c.gone_at is None:
            # the token may overtake the node's final Done: supervise() decides later
            # whether it crashed; the barrier stops waiting for it now
            c.gone_at = time.monotonic()
            return c
        return None

    # -------------------------------------------------------------- crashes

    def crash(self, c: Child, why: str) -> None:
        c.crashed = True
        rc = c.popen.poll() if c.popen is not None else None
        say(f"\n{c.name} died ({why}{'' if rc is None else f', exit code {rc}'}); the others carry on")

    def supervise(self) -> list[Child]:
        """Children that died before their final Done (newly crashed): the process exited
        with an error code, or its liveliness token vanished and the process hangs on.

        A node exits with 0 only after its final Done, which may still be queued here (or
        overtaken by the token's disappearance): that is a finished node, not a crash.
        A remote node has no process here: its token gone without a final Done has crashed."""

        out = []
        now = time.monotonic()
        for c in self.children:
            if (
                c.remote
                and not c.crashed
                and not c.finished
                and c.gone_at is not None
                and now - c.gone_at > multihost.REMOTE_GONE_S
            ):
                self.crash(c, "its liveliness token vanished; it runs on another host")
                out.append(c)
            if c.popen is None or c.crashed or c.finished:
                continue
            rc = c.popen.poll()
            if rc is not None and rc != 0:
                self.crash(c, "process exited")
                out.append(c)
            elif rc is None and c.gone_at is not None and now - c.gone_at > HUNG_S:
                self.crash(c, "its liveliness token vanished; the process hangs")
                out.append(c)
        return out

    # -------------------------------------------------------------- start-up

    def wait_ready(self, pump: Callable[[float], list[Any]], endpoints: list[str], out: Outcome) -> bool:
        """Until every node is up (True), a signal came, or a node or remote robot is late
        (``out.stalled``); ``pump`` handles what the bus delivers meanwhile."""

        deadline = time.monotonic() + STARTUP_BASE_S + STARTUP_S_PER_NODE * len(self.children)
        remote_wait = multihost.REMOTE_WAIT_S if self.wait_s is None else self.wait_s
        remote_deadline = time.monotonic() + remote_wait
        if self.remote_ids:
            ids = multihost.id_ranges(self.remote_ids)
            say(
                f"waiting for {len(self.remote_ids)} remote robots (ids {ids}) to connect to {', '.join(endpoints)} "
                f"(there: python launch.py --connect {endpoints[0]} --robot-ids {ids})"
            )
        last_check = 0.0
        while not self.signals.interrupted:
            pump(READY_POLL_S)
            if time.monotonic() - last_check > SUPERVISE_S:
                self.supervise()
                last_check = time.monotonic()
            waiting = [c for c in self.children if not c.ready and not c.crashed]
            if not waiting:
                return True
            if all(c.remote for c in waiting) and time.monotonic() > remote_deadline:
                ids = multihost.id_ranges(c.index for c in waiting)
                say(f"error: {len(waiting)} remote robots (ids {ids}) did not connect within {remote_wait:g} s")
                out.stalled = True
                return False
            if any(not c.remote for c in waiting) and time.monotonic() > deadline:
                say(f"error: {len(waiting)} nodes did not start in time (e.g. {waiting[0].name}; see its log)")
                out.stalled = True
                return False
        return False

    def live_robots(self) -> int:
        return sum(1 for c in self.children if c.vehicle and not c.crashed)
