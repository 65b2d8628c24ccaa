"""Every message on the bus: one frozen dataclass per type and a versioned binary codec.

Wire format: ``<B version><B type id>`` then the scalar fields packed little-endian in
declaration order (``float`` as f64, ``int`` as i64, ``bool`` as u8); a message may end
with one variable-length field, a tuple of fixed-shape records, sent as a u32 count and
the packed records. Decoding validates version, type, exact length and that every float
is finite; any failure raises :class:`DecodeError`, which transports count and drop.

A float64 round trip is exact, which is what lets the Zenoh run reproduce the in-process
run bit for bit.
"""

from __future__ import annotations

import dataclasses
import math
import operator
import struct
import typing
from dataclasses import dataclass
from typing import Any, ClassVar

from fleet.wire import fast, keys

VERSION = 5  # 2: manifests name the spatial cell; 3: node reports count drops by cause; 4: radio stats;
# 5: telemetry counts stale and forgotten neighbours
# count fault drops and forgotten neighbours


class DecodeError(ValueError):
    """A payload that is not a valid message of the expected type."""


_CODECS: dict[type, "_Codec"] = {}
_BY_ID: dict[int, "_Codec"] = {}
_BY_PATTERN: dict[str, type] = {}


def register(cls: type) -> type:
    """Class decorator: give a frozen message dataclass its codec and topic.

    The class needs ``TYPE`` (a unique u8) and ``TOPIC`` (a template from :mod:`fleet.wire.keys`;
    a ``{robot_id}`` in it is filled from the message's ``robot_id`` field); a spatial one
    (``keys.SPATIAL``) also ``PLACE``, the names of its x and y fields. ``LOSSY = True``
    marks a stream between nodes that the next message replaces (a radio state, a camera fix,
    the target's state): under the realtime clock the fabric may drop it on its way to a
    receiver that cannot keep up, rather than hold up everyone's traffic
    (:class:`fleet.runtime.transport.Bus`). ``GROUND = True`` marks a vehicle's report to the
    ground side (launcher, services, recorder) that no vehicle subscribes to (its truth,
    telemetry, radio counters): the vehicles' lockstep tick leaves its manifest records out
    (:class:`fleet.wire.runtime.VehicleTick`). Subsystems register their own messages this way,
    without editing this module.
    """
    if hasattr(cls, "PLACE") != keys.is_spatial(keys.pattern(cls.TOPIC)):
        raise TypeError(f"{cls.__name__}: a message has a PLACE exactly when its topic is in keys.SPATIAL")
    if cls.TYPE in _BY_ID:
        raise TypeError(f"message type id {cls.TYPE} used twice ({_BY_ID[cls.TYPE].cls.__name__}, {cls.__name__})")
    codec = _Codec(cls)
    _CODECS[cls] = codec
    _BY_ID[cls.TYPE] = codec
    _BY_PATTERN[keys.pattern(cls.TOPIC)] = cls
    return cls


def topic_of(msg: Any) -> str:
    """The topic a message is published on."""
    t = msg.TOPIC
    if "{" not in t:
        return t
    key = (t, msg.robot_id)
    got = _TOPICS.get(key)
    if got is None:
        if len(_TOPICS) > TOPICS_CACHE_MAX:
            _TOPICS.clear()
        got = _TOPICS[key] = t.format(robot_id=msg.robot_id)
    return got


_TOPICS: dict[tuple[str, int], str] = {}  # (template, robot id) -> topic: on every sample's path
TOPICS_CACHE_MAX = 1 << 14


def type_of(topic: str) -> type:
    """The message type a topic carries; ``KeyError`` for a topic the fleet does not use."""
    for pat, cls in _BY_PATTERN.items():
        if keys.matches(pat, topic):
            return cls
    raise KeyError(topic)


def check_sender(topic: str, msg: Any) -> bool:
    """True if a decoded message belongs on the topic it arrived on (type and sender id)."""
    try:
        return type(msg) is type_of(topic) and topic_of(msg) == topic
    except KeyError:
        return False


_CODE = {float: "d", int: "q", bool: "?"}
TAILS_CACHE_MAX = 8  # variable-length fields kept per message type (see _Codec.tails): a small run's
# manifests repeat from one tick to the next; a large run's differ every tick, and 64 of them held ~4 MB


class _Codec:
    def __init__(self, cls: type) -> None:
        self.cls = cls
        hints = typing.get_type_hints(cls)
        fields = [f.name for f in dataclasses.fields(cls)]
        self.names = fields
        self.tail: str | None = None
        scal = []
        for name in fields:
            tp = hints[name]
            if tp in _CODE:
                if self.tail is not None:
                    raise TypeError("variable-length field must be last")
                scal.append(_CODE[tp])
            else:
                (rec,) = [a for a in typing.get_args(tp) if a is not Ellipsis]
                self.tail = name
                self.rec_types = typing.get_args(rec)
                self.rec = struct.Struct("<" + "".join(_CODE[t] for t in self.rec_types))
        self.head = struct.Struct("<BB" + "".join(scal) + ("I" if self.tail else ""))
        self.float_idx = [i for i, n in enumerate(fields[: len(scal)]) if hints[n] is float]
        self.rec_float_idx = [i for i, t in enumerate(self.rec_types) if t is float] if self.tail else []
        # on every sample's path, so in C where it can be: the fields read at once, the float
        # fields picked at once, and a decoded message filled in without the frozen
        # dataclass's per-field __setattr__ (a class with a __post_init__ or slots gets __init__)
        self.values = operator.attrgetter(*fields) if len(fields) > 1 else (lambda msg: (getattr(msg, fields[0]),))
        idx = self.float_idx
        self.floats = operator.itemgetter(*idx) if len(idx) > 1 else (lambda v: tuple(v[i] for i in idx))
        self.plain = not hasattr(cls, "__post_init__") and "__slots__" not in cls.__dict__
        # variable-length fields decoded lately, by their bytes: a lockstep tick's manifest
        # (hundreds of records, every node decodes it every tick) is the same for many ticks,
        # and one tuple for all of them also makes the receivers' caches keyed on it hit
        self.tails: dict[bytes, tuple[Any, ...]] = {}
        # records of four int64 (a manifest's) decoded in C, each record seen before given as
        # the same tuple: most of a tick's hundreds are the tick before's (fleet/wire/_wire.c)
        self.records = (
            fast.wire.records if fast.wire is not None and self.tail is not None and self.rec.format == "<qqqq" else None
        )
        # a fixed-length type decoded in one C call where the extension is built
        # (fleet/wire/fast.py): it accepts only what decode() below accepts; None otherwise
        self.fast = (
            fast.wire.Decoder(cls, tuple(fields), "".join(scal), VERSION, cls.TYPE)
            if fast.wire is not None and self.tail is None and self.plain
            else None
        )

    def encode(self, msg: Any) -> bytes:
        vals = self.values(msg)
        if self.tail is None:
            return self.head.pack(VERSION, self.cls.TYPE, *vals)
        recs = vals[-1]
        return self.head.pack(VERSION, self.cls.TYPE, *vals[:-1], len(recs)) + b"".join(self.rec.pack(*r) for r in recs)

    def _make(self, vals: tuple[Any, ...]) -> Any:
        if not self.plain:
            return self.cls(*vals)
        msg = object.__new__(self.cls)
        msg.__dict__.update(zip(self.names, vals))
        return msg

    def decode(self, data: bytes) -> Any:
        if self.fast is not None and (msg := self.fast(data)) is not None:
            return msg
        return self.decode_py(data)

    def decode_py(self, data: bytes) -> Any:
        """:meth:`decode` in Python alone: the reference the compiled decoder is held to, and
        what says why a payload is refused."""
        n = self.head.size
        if len(data) < n:
            raise DecodeError(f"{self.cls.__name__}: {len(data)} bytes, need at least {n}")
        try:
            vals = self.head.unpack_from(data)
        except struct.error as exc:
            raise DecodeError(str(exc)) from None
        if vals[0] != VERSION or vals[1] != self.cls.TYPE:
            raise DecodeError(f"{self.cls.__name__}: version/type {vals[0]}/{vals[1]}, expected {VERSION}/{self.cls.TYPE}")
        vals = vals[2:]
        if self.float_idx and not all(map(math.isfinite, self.floats(vals))):
            i = next(i for i in self.float_idx if not math.isfinite(vals[i]))
            raise DecodeError(f"{self.cls.__name__}.{self.names[i]} is not finite")
        if self.tail is None:
            if len(data) != n:
                raise DecodeError(f"{self.cls.__name__}: {len(data)} bytes, expected {n}")
            return self._make(vals)
        count = vals[-1]
        if len(data) != n + count * self.rec.size:
            raise DecodeError(f"{self.cls.__name__}: length does not match {count} records")
        tail = data[n:]
        recs = self.tails.get(tail)
        if recs is None:
            recs = (self.records(tail) if self.records is not None else tuple(self.rec.iter_unpack(tail))) if count else ()
            if self.rec_float_idx:  # a manifest has none: its hundreds of records are not walked
                for r in recs:
                    for i in self.rec_float_idx:
                        if not math.isfinite(r[i]):
                            raise DecodeError(f"{self.cls.__name__}.{self.tail} holds a non-finite number")
            if len(self.tails) >= TAILS_CACHE_MAX:
                self.tails.clear()
            self.tails[tail] = recs
        return self._make((*vals[:-1], recs))


@register
@dataclass(frozen=True)
class SimState:
    """A robot's simulator state: the only robot-to-robot data (Section 4.2).

    ``emu_x``/``emu_y`` is the sender's *true* position at send time, an emulation-only
    header the radio uses for its range gate and the transport for its spatial cell
    (``PLACE``, :mod:`fleet.sim.cells`); the receiving controller never sees it.
    """

    TYPE: ClassVar[int] = 1
    TOPIC: ClassVar[str] = keys.SIM
    PLACE: ClassVar[tuple[str, str]] = ("emu_x", "emu_y")  # the fields that give its cell
    LOSSY: ClassVar[bool] = True
    robot_id: int
    tick: int
    t_s: float
    x: float
    y: float
    theta: float
    v: float
    w: float
    emu_x: float
    emu_y: float


@register
@dataclass(frozen=True)
class Truth:
    """Ground truth of one robot (emulation topic: positioning, recorder, metrics)."""

    TYPE: ClassVar[int] = 2
    TOPIC: ClassVar[str] = keys.TRUTH
    GROUND: ClassVar[bool] = True
    robot_id: int
    tick: int
    t_s: float
    x: float
    y: float
    theta: float
    v: float
    w: float


STALE_PERIODS = 2  # Telemetry.stale_neighbours: states older than this many radio periods (one or more lost or late)


@register
@dataclass(frozen=True)
class Telemetry:
    """What the robot's software knows and commands, once per tick (recorder, metrics)."""

    TYPE: ClassVar[int] = 3
    TOPIC: ClassVar[str] = keys.TELEMETRY
    GROUND: ClassVar[bool] = True
    robot_id: int
    tick: int
    t_s: float
    sim_x: float
    sim_y: float
    sim_theta: float
    v_s: float
    w_s: float
    est_x: float
    est_y: float
    est_theta: float
    v_c: float
    w_c: float
    u_v: float
    u_w: float
    sigma_v: float
    sigma_w: float
    neighbours: int
    fix_age_s: float  # age of the newest pose fix used (-1 before the first)
    stale_neighbours: int  # neighbours whose newest state is older than STALE_PERIODS radio periods
    forgotten_neighbours: int  # neighbours forgotten so far (no state for radio.neighbour_timeout_s)


@register
@dataclass(frozen=True)
class TargetState:
    TYPE: ClassVar[int] = 4
    TOPIC: ClassVar[str] = keys.TARGET
    LOSSY: ClassVar[bool] = True
    tick: int
    t_s: float
    x: float
    y: float
    theta: float
    v: float
    w: float


@register
@dataclass(frozen=True)
class RadioStats:
    """Cumulative radio counters of one receiving robot; latency histogram in 1 ms bins."""

    TYPE: ClassVar[int] = 6
    TOPIC: ClassVar[str] = keys.STATS
    GROUND: ClassVar[bool] = True
    robot_id: int
    tick: int
    sent: int
    heard: int
    delivered: int
    dropped_range: int
    dropped_loss: int
    dropped_fault: int  # sent while a partition or link fault held (fleet.scenario.faults)
    forgotten: int  # neighbours forgotten: no state newer than radio.neighbour_timeout_s
    latency_hist_ms: tuple[tuple[int, int], ...]  # (bin ms, count), sparse


@register
@dataclass(frozen=True)
class Impair:
    """Live change of the radio; a negative value leaves that setting unchanged."""

    TYPE: ClassVar[int] = 7
    TOPIC: ClassVar[str] = keys.IMPAIR
    loss: float = -1.0
    burst_len: float = -1.0
    latency_ms: float = -1.0
    jitter_ms: float = -1.0
    range_m: float = -1.0


IMPAIRMENTS = tuple(f.name for f in dataclasses.fields(Impair))  # the radio settings a live change may set


@register
@dataclass(frozen=True)
class LinkImpair:
    """Live override of the radio link between robots ``a`` and ``b``, both ways
    (``fleet impair --link A-B``); a negative value: the radio's own setting."""

    TYPE: ClassVar[int] = 9
    TOPIC: ClassVar[str] = keys.IMPAIR_LINK
    a: int
    b: int
    loss: float = -1.0
    latency_ms: float = -1.0


@register
@dataclass(frozen=True)
class FaultCommand:
    """A live fault (``fleet fault``), in force from the tick it arrives for ``duration_s``
    (< 0: to the end; kill and restart are instants). ``kind`` indexes
    :data:`fleet.scenario.faults.KINDS`; ``groups``: (robot id, group) of a partition. A node
    ignores a command that names no fault of its run."""

    TYPE: ClassVar[int] = 8
    TOPIC: ClassVar[str] = keys.FAULT
    kind: int
    robot: int = -1
    camera: int = -1
    link_a: int = -1
    link_b: int = -1
    duration_s: float = -1.0
    groups: tuple[tuple[int, int], ...] = ()


@register
@dataclass(frozen=True)
class PoseFix:
    """One vehicle's fix from the positioning fusion center (Section 4.5), published on that
    vehicle's own key: a robot hears its own fixes only, whatever the fleet's size. Its
    onboard estimator fuses them with its odometry; the positioning service
    (``positioning/``) publishes them, all fixes of one fusion step with the same
    ``tick``/``t_s``.

    ``capture_t_s`` is when the cameras took the frame, ``sigma_pos_m``/``sigma_theta_rad``
    the noise the fusion center expects of it, ``cameras`` the bit mask of the cameras that
    saw it. (Type 20, one broadcast of every vehicle's fix that each robot decoded whole, is
    retired.)
    """

    TYPE: ClassVar[int] = 13
    TOPIC: ClassVar[str] = keys.POSE
    LOSSY: ClassVar[bool] = True
    robot_id: int
    tick: int
    t_s: float
    capture_t_s: float
    x: float
    y: float
    theta: float
    sigma_pos_m: float
    sigma_theta_rad: float
    cameras: int


Message = Any  # any registered message dataclass


def registered_types() -> list[type]:
    """Every registered message class, by type id."""
    return [c.cls for _, c in sorted(_BY_ID.items())]


def type_count() -> int:
    """How many message types are registered (types are only ever added)."""
    return len(_BY_ID)


def type_by_id(type_id: int) -> type:
    """The message class of a type id; ``KeyError`` for an unknown one."""
    return _BY_ID[type_id].cls


def layout_of(cls: type) -> tuple[list[str], str | None, tuple[type, ...]]:
    """A message class's wire layout: its field names, the name of its variable-length
    field (or ``None``) and that field's record types."""
    c = _CODECS[cls]
    return list(c.names), c.tail, tuple(c.rec_types) if c.tail else ()


def encode(msg: Message) -> bytes:
    return _CODECS[type(msg)].encode(msg)


def decoder(cls: type) -> Any:
    """The function that decodes a payload of message type ``cls`` (what :func:`decode` calls
    for ``expected=cls``, for a payload already ``bytes``); raises :class:`DecodeError`."""
    return _CODECS[cls].decode


def compiled_decoder(cls: type) -> Any:
    """The compiled decoder of message type ``cls`` (:mod:`fleet.wire.fast`), or ``None``
    (a type with a variable-length field, or the extension is not built)."""
    return _CODECS[cls].fast


def decode(data: bytes, expected: type | None = None) -> Message:
    """Decode any message (or only ``expected``); raises :class:`DecodeError`."""
    if len(data) < 2:
        raise DecodeError("payload shorter than the header")
    codec = _CODECS.get(expected) if expected is not None else _BY_ID.get(data[1])
    if codec is None:
        raise DecodeError(f"unknown message type {data[1]}")
    return codec.decode(bytes(data))
