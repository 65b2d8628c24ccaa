"""The Zenoh fabric of a run: session configs and one node's bus.

A run's fabric is one router (a Python session in router mode inside the launcher) listening
on ``tcp/127.0.0.1:<free port>`` and every node process a client of it: clients through a
router are relayed, peers are not (Zenoh 1.9+), and clients need no mesh of connections.
Multicast scouting and gossip are off; only explicit endpoints are used.

:class:`Bus` is what a process sees of it. Nodes speak in topics; :mod:`fleet.wire.keys` maps a
topic to its key expression, with the sender's cell for a spatial message (:mod:`fleet.sim.cells`:
a robot subscribes only to the cells of its listening area, and changes them as it moves,
:meth:`Bus.set_cells`). Every data sample carries an
8-byte *stamp* attachment, the tick it was published in, so a receiver can sort samples by
tick whatever order they arrive in. Data subscribers use FIFO channels that Zenoh fills
without the GIL (a vehicle's bus: one queue, filled on Zenoh's thread); the node's own loop
drains them in :meth:`Bus.poll`, where decoding and validation happen; only the few messages
a loop waits for (clock ticks, dones) wake it. A lockstep node's bus declares to Zenoh each
data key it has accepted a sample on (:meth:`Bus._declare`), so that Zenoh routes its samples
by a cached route instead of matching their keys' text against every subscription.
A sample that does not decode, does not belong on its key or has a bad stamp is counted in
:attr:`Bus.malformed` and dropped; it never raises.
"""

from __future__ import annotations

import base64
import contextlib
import ctypes
import functools
import hmac
import json
import logging
import os
import queue
import re
import socket
import struct
import time
from collections import Counter, OrderedDict
from collections.abc import Iterable, Iterator
from hashlib import blake2b
from pathlib import Path
from threading import get_ident
from typing import Any, NamedTuple

import zenoh

from fleet import nodes
from fleet.runtime import auth
from fleet.sim import cells
from fleet.wire import fast, keys
from fleet.wire import messages as m
from fleet.wire.limits import MAX_PAYLOAD, RunLimits, check

log = logging.getLogger("fleet.runtime.transport")

# what the wake-up queue holds: a data sample, a liveliness change, a tool's request
_DATA, _PRESENCE, _REQUEST = 0, 1, 2
MAX_PUBLISHERS = 256  # declared publishers kept per process (a robot's own topics plus the cells it crossed)
TAG_BYTES = 16  # a sample's signature: 128 bits of keyed BLAKE2b, after its stamp in the attachment
FIRST_SHOWN = 3  # dropped samples logged one by one per cause; then in sums
SUMMARY_EVERY_S = 10.0  # at most one summary line about dropped samples per this interval
FIFO_CAPACITY = 1 << 16  # samples a subscriber holds before Zenoh waits (never, if drained)
POLL_BUDGET = 1 << 14  # items one poll() returns at most: a flood that outpaces decoding must not keep it from returning
FLUSH_S = 20.0  # flush(): the longest wait for the router's answer (a router short of CPU can be
# seconds behind on a busy link at the end: with 5 s, 13 nodes of a 100-robot run gave up and
# their last samples were lost; the launcher waits 15 s or more for missing reports)
# A link silent for this long is closed (Zenoh's default: 10 s). On a machine short of CPU the
# router's receive task for a busy link can wait longer than 10 s to run: it then closed links
# whose samples sat unread in the socket (lost) and the client reconnected (measured at 100
# robots on 2 cores: "RX task failed: expired after 10000 milliseconds", ~20 links a run). A
# killed process's link still closes at once (the kernel closes its socket).
LEASE_MS = 60_000
KEYS_CACHE_MAX = 8192  # data keys whose topic, cell and decoder are kept (a few per robot and cell)
DECLARED_KEYS_MAX = 1024  # data keys a bus declares to Zenoh (_declare) at most, the oldest undeclared beyond
_STAMP = struct.Struct("<q")
_PUT = zenoh.SampleKind.PUT
_AT = struct.Struct("<d")
_wire = fast.wire


_KEPT: set[int] = set()  # threads of Zenoh's whose Python thread state keep_thread_state kept


def keep_thread_state() -> None:
    """Keep the calling thread's Python thread state for the life of the process.

    Called on a thread of Zenoh's inside a callback: zenoh-python takes the GIL there with
    ``PyGILState_Ensure``, which on a thread without a thread state of its own makes one and
    deletes it again at the matching release, so every sample handed over on Zenoh's thread
    (a vehicle's bus, :class:`Bus` ``direct``) paid for a new thread state: a ``gettid`` call,
    and for a Python callback a 16 KB frame stack mapped and unmapped (``strace -k`` of a robot:
    ``_PyObject_ArenaMmap`` under ``_PyThreadState_BumpFramePointerSlow``, ``munmap`` under
    ``tstate_delete_common``). One ``PyGILState_Ensure`` never released keeps the state: later
    ones find it and only take the GIL. Measured at 100 robots in lockstep (half the robots of
    each run with it, README): Zenoh's thread 10-12 % less CPU a tick. A thread that ends
    leaves its (small) state behind; Zenoh's node runtime has one thread (``NODE_ZENOH_RUNTIME``
    in :mod:`fleet.runtime.host`)."""
    _KEPT.add(get_ident())
    ctypes.pythonapi.PyGILState_Ensure()


# ----------------------------------------------------------------------------- configuration


def free_endpoint(host: str = "127.0.0.1") -> str:
    """A ``tcp/<host>:<port>`` endpoint on a port that was free a moment ago."""
    with socket.socket() as s:
        s.bind((host, 0))
        return f"tcp/{host}:{s.getsockname()[1]}"


def _config(mode: str, listen: Iterable[str] = (), connect: Iterable[str] = ()) -> zenoh.Config:
    c = zenoh.Config()
    c.insert_json5("mode", json.dumps(mode))
    c.insert_json5("scouting/multicast/enabled", "false")
    c.insert_json5("scouting/gossip/enabled", "false")
    c.insert_json5("scouting/delay", "0")
    c.insert_json5("listen/endpoints", json.dumps(list(listen)))
    c.insert_json5("connect/endpoints", json.dumps(list(connect)))
    c.insert_json5("transport/link/tx/lease", str(LEASE_MS))
    # No shared memory. Zenoh's default puts every sample of 3 KB or more (a lockstep tick's
    # manifest from 30 robots on) into a shared segment, and each process that reads one
    # starts a thread that wakes every 50 ms to confirm the segments it holds: at 100
    # robots 3 % of the machine, and lockstep 30 and 100 ran 1.06 and 1.29 times as fast
    # without it (README, Performance). Samples here are a few KB at most; a copy costs less.
    c.insert_json5("transport/shared_memory/enabled", "false")
    return c


def router_config(
    listen: Iterable[str], dictionary: Path | None = None, acl: dict[str, Any] | None = None, tls: auth.Tls | None = None
) -> zenoh.Config:
    """The launcher's router: listens only on ``listen``, no scouting; with ``dictionary``
    (``user:password`` lines) it admits only clients that authenticate, with ``acl``
    (:func:`fleet.runtime.auth.acl`) it filters what they may do, with ``tls`` it holds
    the certificate of its ``tls/`` endpoints."""
    c = _config("router", listen=listen)
    if dictionary is not None:
        c.insert_json5("transport/auth/usrpwd/dictionary_file", json.dumps(str(dictionary)))
    if acl is not None:
        c.insert_json5("access_control", json.dumps(acl))
    if tls is not None and tls.cert is not None:
        c.insert_json5("transport/link/tls/listen_certificate", json.dumps(str(tls.cert)))
        c.insert_json5("transport/link/tls/listen_private_key", json.dumps(str(tls.key)))
    return c


def client_config(
    connect: Iterable[str], cred: auth.Credential | None = None, ca: Path | None = None, ca_pem: str | None = None
) -> zenoh.Config:
    """A node process or tool: a client of the run's router, listening nowhere; ``cred``:
    its user and password; ``ca`` (a file) or ``ca_pem`` (its text): the certificate the
    router's TLS certificate must chain to."""
    c = _config("client", connect=connect)
    if cred is not None:
        c.insert_json5("transport/auth/usrpwd", json.dumps({"user": cred.user, "password": cred.password}))
    if ca is not None:
        c.insert_json5("transport/link/tls/root_ca_certificate", json.dumps(str(ca)))
    elif ca_pem is not None:
        c.insert_json5("transport/link/tls/root_ca_certificate_base64", json.dumps(base64.b64encode(ca_pem.encode()).decode()))
    return c


def zenoh_logging() -> None:
    """Let Zenoh's own log through to stderr at level ``FLEET_ZENOH_LOG`` (e.g. ``warn``), if
    set: a development aid (Zenoh logs nothing unless asked)."""
    level = os.environ.get("FLEET_ZENOH_LOG")
    if level:
        zenoh.init_log_from_env_or(level)


def error_text(exc: BaseException) -> str:
    """One line of a Zenoh error, without the Rust source location it carries."""
    text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
    return re.sub(r"\s+at /\S+", "", text).rstrip(".] ") or type(exc).__name__


def open_session(conf: zenoh.Config, timeout_s: float = 10.0) -> zenoh.Session:
    """``zenoh.open`` that retries while the router is not reachable yet (clients fail at once).

    Use it as ``with closing(open_session(conf)) as session:``: an unclosed session with
    callback subscribers keeps the interpreter from exiting.
    """
    zenoh_logging()
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            return zenoh.open(conf)
        except zenoh.ZError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.05)


@contextlib.contextmanager
def closing(session: zenoh.Session) -> Iterator[zenoh.Session]:
    """``with closing(session) as session:``, as ``with session:`` but a close that fails
    (Zenoh gives up closing after a timeout, seen with 100 clients at once) is one line of
    log, not an exception: what the run had to say was said before it."""
    try:
        yield session
    finally:
        try:
            session.close()
        except zenoh.ZError as exc:
            log.warning("closing the Zenoh session: %s", error_text(exc))


def key(run: str, topic: str) -> str:
    """The key expression of a topic (or topic pattern) in a run."""
    return keys.key(run, topic)


# ----------------------------------------------------------------------------- stamps


def sign_py(secret: bytes, key_expr: bytes, payload: bytes, stamp_bytes: bytes) -> bytes:
    """The signature of a sample: keyed BLAKE2b (a MAC by design, RFC 7693) of its key, stamp
    and payload under the run's secret, :data:`TAG_BYTES` long (2.5x cheaper than HMAC-SHA256
    for a sample's ~100 bytes; every sample is signed once and checked by each receiver)."""
    return blake2b(key_expr + b"\0" + stamp_bytes + payload, key=secret, digest_size=TAG_BYTES).digest()


def verified_py(secret: bytes, key_expr: bytes, payload: bytes, att: bytes) -> bytes | None:
    """``att`` (a stamp, then its :func:`sign` signature) without the signature if that is the
    sample's signature (compared in constant time), else ``None``."""
    if len(att) < TAG_BYTES or not hmac.compare_digest(att[-TAG_BYTES:], sign_py(secret, key_expr, payload, att[:-TAG_BYTES])):
        return None
    return att[:-TAG_BYTES]


# the two on every sample's path: compiled, the same bytes, where fleet.wire.fast is built
sign = sign_py if _wire is None else _wire.sign
verified = verified_py if _wire is None else _wire.verify


def stamp(k: int) -> bytes:
    return _STAMP.pack(k)


def read_stamp(att: bytes | None) -> int | None:
    """The tick a sample was published in; ``None`` if unstamped; ``ValueError`` if garbled."""
    if att is None:
        return None
    if len(att) != _STAMP.size:
        raise ValueError(f"stamp of {len(att)} bytes")
    return _STAMP.unpack(att)[0]


# ----------------------------------------------------------------------------- the bus


class Outgoing(NamedTuple):
    """A message ready to be sent (:meth:`Bus.prepare`): its publisher, payload, attachment
    (stamp and signature), topic and cell."""

    pub: Any
    payload: bytes
    attachment: bytes | None
    topic: str
    cell: cells.Cell | None


class Received(NamedTuple):
    """A decoded, validated sample: its topic, the message, the tick it was published in,
    and the cell it was published under (spatial topics with cells on, else ``None``)."""

    topic: str
    msg: m.Message
    stamp: int | None
    cell: cells.Cell | None = None


class Request(NamedTuple):
    """A tool's request to forward control message ``msg`` on ``topic`` at sim time ``at_s``."""

    topic: str
    msg: m.Message
    at_s: float | None


class Presence(NamedTuple):
    """A liveliness change: node ``name`` appeared (``alive``) or went away."""

    name: str
    alive: bool


class Bus:
    """One process's publishers and subscribers; what they receive comes out of :meth:`poll`,
    decoded and checked.

    Parameters
    ----------
    session : zenoh.Session
        The open session (router or client).
    run : str
        The run's key segment.
    cell_m : float
        Side of the spatial cells (the scenario's ``radio.cell_m``; 0: no cells).
    limits : RunLimits, optional
        The run's ids and ticks (:func:`run_limits`): a sample that names others is dropped.
    secret : bytes, optional
        The run's secret (``run.json``): every sample published is signed with it, and every
        sample received must carry a valid signature (tools' requests excepted: the launcher
        signs what it forwards), so nothing but the run's processes can make a node act.
    lossy : bool, optional
        Publish the message types marked ``LOSSY`` (:func:`fleet.wire.messages.register`: the
        streams between nodes that the next message replaces) with Zenoh's ``DROP``
        congestion control, everything else with ``BLOCK``. The realtime clock's nodes do:
        the router forwards a sample with the sender's congestion control, and a ``BLOCK``
        sample towards a receiver that cannot keep up holds up the router's thread and every
        link it serves (at 100 robots on 2 cores, runs in which some robots' truth and final
        reports arrived seconds late, then not at all). Lockstep counts every sample: all ``BLOCK``.
    direct : bool, optional
        A vehicle's bus: Zenoh's thread hands every data sample to one queue itself (the
        queue's ``put``, a C call: no Python runs there) and runs the wake callbacks itself
        (no thread in between), and a wait for data (:meth:`poll` with ``data_wakes``) ends
        when a sample comes instead of at its next look. Not for a process whose Python is
        busy while samples pour in (the launcher, whose Zenoh threads are the router's; the
        services; the recorder): Zenoh's thread would wait for the GIL at every sample.
    declare_keys : bool, optional
        Declare to Zenoh each data key a sample is accepted on (:meth:`_declare`; the
        default). A node of a realtime run does not: at 100 robots the router, which runs
        ahead of the vehicles, spent more on their declarations than they saved (8 pairs of
        runs: +4-9 % launcher CPU, robot CPU unchanged, more deadline misses in 5); in
        lockstep at 30 robots they save 6-14 % of a robot's CPU (the README's "Declared keys").
    """

    def __init__(
        self,
        session: zenoh.Session,
        run: str,
        cell_m: float = 0.0,
        limits: RunLimits | None = None,
        secret: bytes | None = None,
        lossy: bool = False,
        direct: bool = False,
        declare_keys: bool = True,
    ):
        self.session, self.run, self.cell_m, self.limits, self.secret = session, run, cell_m, limits, secret
        self.lossy, self.declare_keys = lossy, declare_keys
        self._cell_subs: dict[tuple[str, cells.Cell | None], Any] = {}  # (pattern, cell or None: every cell)
        self.cell_changes = 0  # cell subscribers declared and undeclared after the first
        self._q: queue.SimpleQueue[tuple[int, Any]] = queue.SimpleQueue()
        self._subs: list[Any] = []
        self._fifos: list[Any] = []  # data subscribers with FIFO channels, drained by poll()
        # a direct bus's data samples, in arrival order, handed over on Zenoh's thread
        self._data: queue.SimpleQueue[Any] | None = queue.SimpleQueue() if direct else None
        self._spill: list[Any] = []  # what undeclared cell subscribers held, for the next poll
        self._keys: dict[str, tuple[str, cells.Cell | None, bytes, Any, Any]] = {}  # key expression -> _route()
        self._declared: dict[str, zenoh.KeyExpr | None] = {}  # data keys declared (None: noted), oldest first
        self._to_declare: list[str] = []  # noted by _declare, declared by the next poll()
        self._pubs: OrderedDict[tuple[str, cells.Cell | None], tuple[zenoh.Publisher, bytes]] = OrderedDict()  # LRU
        self.malformed = 0
        self.malformed_by_cause: Counter[str] = Counter()  # causes of fleet.wire.limits.CAUSES
        self._throttle = Throttle()
        self.received: Counter[str] = Counter()  # accepted samples per topic
        self.published: Counter[str] = Counter()  # samples published per topic

    @property
    def direct(self) -> bool:
        """A direct bus (see the class): its data goes to one queue."""
        return self._data is not None

    # -------------------------------------------------------------- declarations

    def subscribe(self, pattern: str, wake: bool = False) -> None:
        """Receive every sample on topics matching ``pattern`` (see :mod:`fleet.wire.keys`).

        Data goes into a FIFO channel that Zenoh fills without the GIL and :meth:`poll`
        drains, so a busy process never stalls Zenoh's threads (a callback would make them
        wait for the GIL: throughput collapses and, in the launcher, the router stalls for
        everyone); on a ``direct`` bus into its one data queue. ``wake``: a callback (on a
        Python thread of its own; on a direct bus on Zenoh's) that also ends a waiting
        :meth:`poll`; for the few messages a loop waits for (ticks, dones).
        """
        k = keys.subscriber_key(self.run, pattern)
        if wake:
            q, keep = self._q, self.direct

            def on_sample(sample: zenoh.Sample) -> None:
                if keep and get_ident() not in _KEPT:  # on Zenoh's thread: see keep_thread_state
                    keep_thread_state()
                q.put((_DATA, sample))

            self._subs.append(self.session.declare_subscriber(k, zenoh.handlers.Callback(on_sample, indirect=not self.direct)))
        else:
            self._subs.append(self._data_subscriber(k))

    def _data_subscriber(self, k: str) -> Any:
        """A data subscriber on key expression ``k``: into the data queue (a direct bus), or
        a FIFO channel that :meth:`poll` drains."""
        if self._data is not None:  # the queue's own put, a C call: no Python runs on Zenoh's thread
            return self.session.declare_subscriber(k, zenoh.handlers.Callback(self._data.put, indirect=False))
        sub = self.session.declare_subscriber(k, zenoh.handlers.FifoChannel(FIFO_CAPACITY))
        self._fifos.append(sub)
        return sub

    def set_cells(self, pattern: str, wanted: Iterable[cells.Cell] | None, counted: bool = True) -> None:
        """Subscribe to spatial ``pattern`` in exactly the cells ``wanted`` (``None``: in every
        cell, one subscriber): declare the new ones, undeclare the others (after taking what
        they hold). ``counted``: add to :attr:`cell_changes` (not for the first declaration)."""
        wanted = {None} if wanted is None else set(wanted)
        have = {c for p, c in self._cell_subs if p == pattern}
        for c in sorted(wanted - have, key=str):  # the new ones first: no gap when every cell and cells swap
            self._cell_subs[(pattern, c)] = self._data_subscriber(keys.subscriber_key(self.run, pattern, c))
        for c in have - wanted:  # a sample both held is taken twice (the inbox files it once)
            sub = self._cell_subs.pop((pattern, c))
            if sub in self._fifos:  # what it holds is kept (a direct bus's samples are in its queue)
                self._fifos.remove(sub)
                self._take(sub, self._spill)
            sub.undeclare()
        if counted:
            self.cell_changes += len(have ^ wanted)

    def accept_requests(self) -> None:
        """Receive :class:`Request` items: control messages tools ask to be forwarded."""
        q = self._q

        def on_request(sample: zenoh.Sample) -> None:
            q.put((_REQUEST, sample))

        self._subs.append(
            self.session.declare_subscriber(key(self.run, keys.request_topic("**")), zenoh.handlers.Callback(on_request))
        )

    def watch_liveliness(self) -> None:
        """Receive :class:`Presence` events for every node of the run (current ones included)."""
        q = self._q

        def on_token(sample: zenoh.Sample) -> None:
            q.put((_PRESENCE, sample))

        self._subs.append(
            self.session.liveliness().declare_subscriber(
                keys.liveliness_pattern(self.run), zenoh.handlers.Callback(on_token), history=True
            )
        )

    def alive(self, name: str) -> zenoh.LivelinessToken:
        """Declare this node alive; the token vanishes with the process (even on SIGKILL)."""
        return self.session.liveliness().declare_token(keys.liveliness_key(self.run, name))

    def _publisher(self, topic: str, cell: cells.Cell | None = None, cls: type | None = None) -> tuple[zenoh.Publisher, bytes]:
        """The publisher of a topic (and cell) of message type ``cls``, with its key expression
        encoded (for signing); ``DROP`` congestion control for a ``LOSSY`` type on a lossy bus
        (see the class), else ``BLOCK`` (a full queue waits instead of dropping; lockstep counts
        every sample)."""
        got = self._pubs.get((topic, cell))
        if got is None:
            key_expr = keys.data_key(self.run, topic, cell)
            pub = self.session.declare_publisher(key_expr, congestion_control=congestion_control(cls, self.lossy))
            if len(self._pubs) >= MAX_PUBLISHERS:  # a robot crossing the arena leaves cells behind
                _, (old, _) = self._pubs.popitem(last=False)  # the least recently used one
                old.undeclare()
            got = self._pubs[(topic, cell)] = (pub, key_expr.encode())
        else:
            self._pubs.move_to_end((topic, cell))
        return got

    # -------------------------------------------------------------- sending

    def cell_of(self, msg: m.Message) -> cells.Cell | None:
        """The cell a message is published under (``None``: not spatial, or no cells)."""
        place = getattr(msg, "PLACE", None)
        if place is None or self.cell_m <= 0:
            return None
        return cells.cell_of(getattr(msg, place[0]), getattr(msg, place[1]), self.cell_m)

    def publish(self, msg: m.Message, k: int | None = None) -> tuple[str, cells.Cell | None]:
        """Publish a message on its topic, stamped with tick ``k`` and, on a bus with the
        run's secret, signed; return (topic, cell)."""
        out = self.prepare(msg, k)
        self.put(out)
        return out.topic, out.cell

    def prepare(self, msg: m.Message, k: int | None = None) -> Outgoing:
        """What :meth:`publish` sends, made ready (encoded, stamped, signed) but not sent: a
        node makes a tick's messages ready, then :meth:`put` sends them back to back, so that
        Zenoh's thread, woken by the first, finds the others there too and writes them to the
        socket in one batch."""
        topic = m.topic_of(msg)
        cell = self.cell_of(msg)
        payload = m.encode(msg)
        att = b"" if k is None else stamp(k)
        pub, key_expr = self._publisher(topic, cell, type(msg))
        if self.secret is not None:
            att += sign(self.secret, key_expr, payload, att)
        return Outgoing(pub, payload, att or None, topic, cell)

    def put(self, out: Outgoing) -> None:
        """Send a message :meth:`prepare` made ready."""
        out.pub.put(out.payload, attachment=out.attachment)
        self.published[out.topic] += 1

    def flush(self, timeout_s: float = FLUSH_S) -> bool:
        """Wait until what this session has published has reached the router: a query sent
        after it on the same link is routed after it (a link keeps its order), so its answer
        means the samples before it are through. A process that exits right after its last
        samples needs this: closing the session does not wait for its transmission queue, and
        under load the last samples (a node's final report) were lost. Gives up after ``timeout_s``;
        whether the router's answer came (a description, or its refusal where access control
        keeps nodes from asking: either way the query went through) before that (if not, the
        samples may still be lost: the caller says so)."""
        deadline = time.monotonic() + timeout_s
        try:
            for _ in self.session.get(keys.RUN_INFO, timeout=timeout_s):
                pass
        except zenoh.ZError:
            return False
        return time.monotonic() < deadline  # a query the router never finished ends at its timeout

    def put_raw(self, topic: str, payload: bytes, attachment: bytes | None = None) -> None:
        """Publish arbitrary bytes on a topic (tools and tests; nodes use :meth:`publish`)."""
        self.session.put(key(self.run, topic), payload, attachment=attachment)

    # -------------------------------------------------------------- receiving

    def poll(
        self, timeout_s: float = 0.0, wake_only: bool = False, data_wakes: bool = False
    ) -> list[Received | Presence | Request]:
        """Everything that has arrived (at most :data:`POLL_BUDGET` items; the rest waits for
        the next call), decoded and validated. If nothing has, wait up to ``timeout_s`` for a
        *wake* item (see :meth:`subscribe`), then collect what arrived meanwhile; data alone
        does not end the wait, but with ``data_wakes`` on a direct bus a data sample ends it
        too (a wait for data that is on its way: a lockstep tick's last inputs).
        ``wake_only``: the wake items only, the data left for a later call (a node that reads
        its data once a tick starts reads it once a tick, not at every wait)."""
        if self._to_declare:
            self._declare_noted()
        out: list[Received | Presence | Request] = []
        if not wake_only:
            self._drain(out)
        waited = not out and bool(timeout_s)
        try:
            if not waited:
                item = self._q.get_nowait()
            elif data_wakes and self._data is not None and not wake_only and self._q.empty():
                try:  # the wake items are looked at after it, and at the next call
                    self._take_one(self._data.get(timeout=timeout_s), out)
                except queue.Empty:
                    pass
                item = self._q.get_nowait()
            else:
                item = self._q.get(timeout=timeout_s)
        except queue.Empty:
            if waited and not wake_only or wake_only and self._data is not None and self._data.qsize() > FIFO_CAPACITY:
                self._drain(out)  # what came meanwhile (or a flood, read and dropped rather than held)
            return out
        while True:
            kind, sample = item
            got = (
                self._accept(sample) if kind == _DATA else self._presence(sample) if kind == _PRESENCE else self._request(sample)
            )
            if got is not None:
                out.append(got)
            if len(out) >= POLL_BUDGET:
                return out
            try:
                item = self._q.get_nowait()
            except queue.Empty:
                break
        if not wake_only:
            self._drain(out)
        return out

    def _drain(self, out: list[Any]) -> None:
        if self._spill:
            out.extend(self._spill)
            self._spill.clear()
        for sub in self._fifos:
            self._take(sub, out, POLL_BUDGET)
        q = self._data
        if q is not None and not q.empty():
            if _wire is not None:  # the samples there now (this thread is the queue's only reader)
                _wire.drain(q.get_nowait, out, POLL_BUDGET, self._keys, self._accept, _PUT, q.qsize())
            else:
                for _ in range(min(q.qsize(), max(POLL_BUDGET - len(out), 0))):
                    self._take_one(q.get_nowait(), out)

    def _take_one(self, sample: zenoh.Sample, out: list[Any]) -> None:
        """Accept one data sample into ``out``, as :meth:`_take` does."""
        if _wire is not None:
            _wire.drain([sample].pop, out, -1, self._keys, self._accept, _PUT, 1)
            return
        got = self._accept(sample)
        if got is not None:
            out.append(got)

    def _take(self, sub: Any, out: list[Any], budget: int | None = None) -> None:
        """Decode what ``sub`` holds into ``out``, until ``out`` holds ``budget`` items."""
        if _wire is not None:  # each sample through its key's compiled route (_route), in one C loop
            _wire.drain(sub, out, -1 if budget is None else budget, self._keys, self._accept, _PUT)
            return
        while (budget is None or len(out) < budget) and (sample := sub.try_recv()) is not None:
            got = self._accept(sample)
            if got is not None:
                out.append(got)

    def _presence(self, sample: zenoh.Sample) -> Presence | None:
        try:
            name = keys.node_from_liveliness(self.run, str(sample.key_expr))
        except KeyError:
            return None
        return Presence(name, sample.kind == zenoh.SampleKind.PUT)

    def _request(self, sample: zenoh.Sample) -> Request | None:
        got = self._accept(sample, request=True)
        if got is None:
            return None
        try:
            att = sample.attachment
            at_s = read_request_at(att.to_bytes() if att is not None else None)
        except ValueError as exc:
            self.drop("bad stamp", str(sample.key_expr), str(exc))
            return None
        return Request(got.topic, got.msg, at_s)

    def drop(self, cause: str, key_expr: str, detail: str = "") -> None:
        """Count a dropped sample under its cause (one of :data:`fleet.wire.limits.CAUSES`);
        the log says so for the first few of each cause, then once per interval in sum."""
        self.malformed += 1
        self.malformed_by_cause[cause] += 1
        self._throttle.note(cause, key_expr, detail)

    def _route(self, key_expr: str) -> tuple[str, cells.Cell | None, bytes, Any, Any]:
        """What a data key says: its topic and cell (:func:`fleet.wire.keys.split_key`), the
        key encoded (for the signature), the decoder of the topic's message type (``None``:
        the fleet has no type for it) and its compiled route (:meth:`_compiled`); cached, a
        run has a few keys per robot and cell."""
        got = self._keys.get(key_expr)
        if got is None:
            topic, cell = keys.split_key(self.run, key_expr)  # raises for a foreign or garbled key
            key_bytes = key_expr.encode()
            got = (topic, cell, key_bytes, _decoder_of(topic), self._compiled(topic, cell, key_expr))
            if len(self._keys) > KEYS_CACHE_MAX:
                self._keys.clear()
            self._keys[key_expr] = got
        return got

    def _compiled(self, topic: str, cell: cells.Cell | None, key_expr: str) -> Any:
        """:meth:`_accept` of a data sample on one key in one C call (``fleet.wire._wire.Route``:
        the signature, the decoding, the sender and the cell against the key, the run's limits,
        the stamp), for a fixed-length message type whose checks it can make; ``None`` where
        it cannot (a type with a variable-length field, a key whose samples the checks below
        would all drop, no extension). It accepts a sample only where :meth:`_accept` would,
        and gives what it would; for anything else :meth:`_take` runs :meth:`_accept`, which
        says why (``tests/test_fast_wire.py``); the first sample it accepts notes the key for
        declaring (:meth:`_declare`)."""
        if _wire is None:
            return None
        try:
            cls = m.type_of(topic)
        except KeyError:
            return None
        dec = m.compiled_decoder(cls)
        if dec is None:
            return None
        place = getattr(cls, "PLACE", None) if self.cell_m > 0 else None
        if (place is None) != (cell is None):  # cell_of(msg) would differ from the key's cell
            return None
        rid = _topic_id(cls.TOPIC, topic)
        if rid is False:
            return None
        lim = self.limits
        limits = None if lim is None else (lim.robots, lim.ticks, lim.nodes)
        try:  # refused for a type whose id, tick or node field is not an integer (a plug-in's)
            return _wire.Route(
                dec,
                Received,
                topic,
                cell,
                self.received,
                self.secret,
                key_expr.encode(),
                self.cell_m,
                place,
                rid,
                limits,
                functools.partial(self._declare, key_expr) if self.declare_keys else None,
            )
        except (TypeError, ValueError):
            return None

    def _accept(self, sample: zenoh.Sample, request: bool = False) -> Received | None:
        key_expr = str(sample.key_expr)
        try:
            if request:
                topic, cell = keys.topic_from_key(self.run, key_expr)[len(keys.request_topic("")) :], None
                decode = _decoder_of(topic)
            else:
                topic, cell, key_bytes, decode, _ = self._route(key_expr)
        except KeyError:
            self.drop("foreign key", key_expr)
            return None
        except ValueError:
            self.drop("bad cell in the key", key_expr)
            return None
        if sample.kind != _PUT:
            self.drop("not a put", key_expr)
            return None
        payload = sample.payload.to_bytes()
        raw = sample.attachment
        att = raw.to_bytes() if raw is not None else b""
        if self.secret is not None and not request:
            got = verified(self.secret, key_bytes, payload, att)
            if got is None:
                self.drop("unsigned", key_expr)
                return None
            att = got
        elif not request and len(att) in (TAG_BYTES, _STAMP.size + TAG_BYTES):
            att = att[:-TAG_BYTES]  # a listener without the run's secret reads signed samples unchecked
        if decode is None:
            self.drop("no message type for this topic", key_expr)
            return None
        if len(payload) > MAX_PAYLOAD:
            self.drop("oversized", key_expr, f"{len(payload)} bytes")
            return None
        try:
            msg = decode(payload)
        except m.DecodeError as exc:
            self.drop("undecodable", key_expr, str(exc))
            return None
        if m.topic_of(msg) != topic:  # with the type check above: fleet.wire.messages.check_sender
            self.drop("sender does not match the key", key_expr)
            return None
        if not request and cell != self.cell_of(msg):
            self.drop("cell does not match the key", key_expr)
            return None
        if self.limits is not None:
            why = check(msg, self.limits)
            if why is not None:
                self.drop("outside the run", key_expr, why)
                return None
        if request:
            return Received(topic, msg, None)
        try:
            st = read_stamp(att or None)
        except ValueError as exc:
            self.drop("bad stamp", key_expr, str(exc))
            return None
        if st is not None and self.limits is not None and not self.limits.tick_ok(st):
            self.drop("bad stamp", key_expr, f"stamp {st}")
            return None
        self.received[topic] += 1
        self._declare(key_expr)
        return Received(topic, msg, st, cell)

    def _declare(self, key_expr: str) -> None:
        """Note a data key to declare to Zenoh, once a sample on it is accepted (a signed one, on
        a signed run: nothing from outside the run makes a bus declare); :meth:`poll` declares
        it, on the loop's thread (this may run on Zenoh's, which must not wait for Zenoh).
        Zenoh then routes the key's samples by a cached route, here and at the router, and the
        router names it by a number: an undeclared key's every sample is matched, by its
        text, against every subscription (``Resource::get_matches``, a third of a robot's Zenoh
        thread at 100 robots)."""
        if self.declare_keys and key_expr not in self._declared:
            self._declared[key_expr] = None
            self._to_declare.append(key_expr)

    def _declare_noted(self) -> None:
        """Declare the keys :meth:`_declare` noted; beyond :data:`DECLARED_KEYS_MAX`, undeclare
        the oldest and drop its route (its next sample comes through :meth:`_accept`, which
        notes it again)."""
        while self._to_declare:
            key_expr = self._to_declare.pop(0)
            while len(self._declared) > DECLARED_KEYS_MAX:
                old = next(iter(self._declared))
                ke = self._declared.pop(old)
                self._keys.pop(old, None)
                if ke is not None:
                    with contextlib.suppress(zenoh.ZError):
                        self.session.undeclare(ke)
            if key_expr in self._declared:
                with contextlib.suppress(zenoh.ZError):  # a closed session: the key stays undeclared
                    self._declared[key_expr] = self.session.declare_keyexpr(key_expr)


def congestion_control(cls: type | None, lossy: bool) -> zenoh.CongestionControl:
    """How a message of type ``cls`` is published: ``DROP`` for a ``LOSSY`` type on a lossy bus
    (the realtime clock's, :class:`Bus`), else ``BLOCK``."""
    return zenoh.CongestionControl.DROP if lossy and getattr(cls, "LOSSY", False) else zenoh.CongestionControl.BLOCK


def _topic_id(template: str, topic: str) -> int | None | bool:
    """The robot id a message of topic ``template`` must carry to be on ``topic``
    (:func:`fleet.wire.messages.topic_of`): ``None`` if the template names no id and is the
    topic; ``False`` if this cannot tell (no message of the template has this topic, or the
    template is not one it reads)."""
    if "{" not in template:
        return None if template == topic else False
    if template.count("{") != 1 or "{robot_id}" not in template:
        return False
    head, _, tail = template.partition("{robot_id}")
    text = topic[len(head) : len(topic) - len(tail)] if topic.startswith(head) and topic.endswith(tail) else ""
    if not re.fullmatch(r"-?[0-9]+", text) or template.format(robot_id=int(text)) != topic:
        return False
    return int(text)


def _decoder_of(topic: str) -> Any:
    """The decoder of the message type a topic carries; ``None`` if the fleet has none for it."""
    try:
        return m.decoder(m.type_of(topic))
    except KeyError:
        return None


class Throttle:
    """Log lines about dropped samples, rate-limited: the first :data:`FIRST_SHOWN` of each
    cause, then one line per :data:`SUMMARY_EVERY_S` with the counts since the last."""

    def __init__(self, clock: Any = time.monotonic) -> None:
        self.clock = clock
        self.shown: Counter[str] = Counter()
        self.since: Counter[str] = Counter()
        self.last = clock()

    def note(self, cause: str, key_expr: str, detail: str = "") -> None:
        self.shown[cause] += 1
        if self.shown[cause] <= FIRST_SHOWN:
            log.warning("dropped a sample on %s: %s%s", key_expr, cause, f" ({detail})" if detail else "")
            return
        self.since[cause] += 1
        now = self.clock()
        if now - self.last >= SUMMARY_EVERY_S:
            log.warning(
                "dropped %d more samples in the last %.0f s: %s",
                sum(self.since.values()),
                now - self.last,
                ", ".join(f"{c} {n}" for c, n in self.since.most_common()),
            )
            self.since.clear()
            self.last = now


def run_limits(s: Any) -> RunLimits:
    """The ids and ticks of a run of scenario ``s`` (every node kind's node ids, the
    on-request ones such as the recorder's included)."""
    ids = {nodes.node_id(k.name, i) for k in nodes.kinds() for i in range(max(1, k.count(s)))}
    return RunLimits(s.run.robots, s.ticks, frozenset(ids))


# ----------------------------------------------------------------------------- tools


def request_at(at_s: float | None) -> bytes | None:
    """The attachment of a control request: the sim time to apply it at (None: next tick)."""
    return None if at_s is None else _AT.pack(at_s)


def read_request_at(att: bytes | None) -> float | None:
    if att is None:
        return None
    if len(att) != _AT.size:
        raise ValueError(f"request time of {len(att)} bytes")
    (t,) = _AT.unpack(att)
    if t != t:  # NaN
        raise ValueError("request time is NaN")
    return t


def send_control(
    msg: m.Message,
    *,
    connect: str,
    run: str,
    at_s: float | None = None,
    cred: auth.Credential | None = None,
    ca: Path | None = None,
) -> None:
    """Ask a running launcher to forward a control message (e.g. :class:`fleet.wire.messages.Impair`)
    to its nodes, at the next tick or at sim time ``at_s``.

    The launcher re-publishes it on the message's own topic inside the lockstep barrier, so
    every subscriber applies it at the same tick.
    """
    with closing(open_session(client_config([connect], cred, ca), timeout_s=2.0)) as session:
        session.put(key(run, keys.request_topic(m.topic_of(msg))), m.encode(msg), attachment=request_at(at_s))
