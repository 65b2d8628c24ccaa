"""Runtime: every node in its own OS process over Zenoh, or all in one process.

``transport`` (the Zenoh bus: keys, codec, FIFO channels, drops), ``clock`` (the lockstep
barrier and the realtime epoch, pure), ``host`` (one node in its process under a clock),
``inbox``/``outbox`` (what a node's process hears and says, manifests), ``children``
(starting, reaping and stopping node processes), ``rundir`` (run directories and
``run.json``), ``launcher`` (the router and the run's set-up, dispatching to ``supervisor``:
the children's presence and crashes, ``drivers``: the clock loops, ``collector``: the record,
the nodes' reports and the summary, ``outcome``: how the run went), ``progress`` (the
status line),
``multihost`` (one run split across machines) with ``rundesc`` (its run description), ``inproc`` (the in-memory bus, lockstep) and
``control`` (tools that reach a running fleet), ``auth`` (who may speak: credentials, the router's
access control, TLS). The runtime builds nodes only through
:mod:`fleet.nodes` and never names a node kind.
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys

PR_SET_PDEATHSIG = 1  # prctl(2): a signal when the parent dies


class RunError(Exception):
    """A run that cannot start or go on (a taken port, an uncreatable directory, a refused
    remote side); the message is one line, fit for a terminal."""


def die_with_parent(parent_pid: int) -> None:
    """Get SIGTERM when process ``parent_pid`` (the launcher, a sweep) dies, even by SIGKILL;
    exit now if it is already gone. For every process the fleet starts (nodes, workers)."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
    except (OSError, AttributeError):  # not Linux: the parent-pid check below still works
        pass
    if os.getppid() != parent_pid:
        sys.exit(0)
