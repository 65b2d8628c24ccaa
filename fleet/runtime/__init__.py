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


class RunError(Exception):
    """A run that cannot start or go on (a taken port, an uncreatable directory, a refused
    remote side); the message is one line, fit for a terminal."""
