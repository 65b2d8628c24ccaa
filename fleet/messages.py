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
import struct
import typing
from dataclasses import dataclass
from typing import Any, ClassVar

VERSION = 1


class DecodeError(ValueError):
    """A payload that is not a valid message of the expected type."""


@dataclass(frozen=True)
class SimState:
    """A robot's simulator state: the only robot-to-robot data (Section 4.2).

    ``emu_x``/``emu_y`` is the sender's *true* position at send time, an emulation-only
    header the radio uses for its range gate; the receiving controller never sees it.
    """

    TYPE: ClassVar[int] = 1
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


@dataclass(frozen=True)
class Truth:
    """Ground truth of one robot (emulation topic: positioning, recorder, metrics)."""

    TYPE: ClassVar[int] = 2
    robot_id: int
    tick: int
    t_s: float
    x: float
    y: float
    theta: float
    v: float
    w: float


@dataclass(frozen=True)
class Telemetry:
    """What the robot's software knows and commands, once per tick (recorder, metrics)."""

    TYPE: ClassVar[int] = 3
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


@dataclass(frozen=True)
class TargetState:
    TYPE: ClassVar[int] = 4
    tick: int
    t_s: float
    x: float
    y: float
    theta: float
    v: float
    w: float


@dataclass(frozen=True)
class PoseFixes:
    """The fusion center's broadcast: one pose per detected vehicle, captured at ``capture_t_s``."""

    TYPE: ClassVar[int] = 5
    tick: int
    t_s: float
    capture_t_s: float
    fixes: tuple[tuple[int, float, float, float], ...]  # (robot_id, x, y, theta)


@dataclass(frozen=True)
class RadioStats:
    """Cumulative radio counters of one receiving robot; latency histogram in 1 ms bins."""

    TYPE: ClassVar[int] = 6
    robot_id: int
    tick: int
    sent: int
    heard: int
    delivered: int
    dropped_range: int
    dropped_loss: int
    latency_hist_ms: tuple[tuple[int, int], ...]  # (bin ms, count), sparse


@dataclass(frozen=True)
class Impair:
    """Live change of the radio; a negative value leaves that setting unchanged."""

    TYPE: ClassVar[int] = 7
    loss: float = -1.0
    burst_len: float = -1.0
    latency_ms: float = -1.0
    jitter_ms: float = -1.0
    range_m: float = -1.0


MESSAGE_TYPES: tuple[type, ...] = (SimState, Truth, Telemetry, TargetState, PoseFixes, RadioStats, Impair)
Message = SimState | Truth | Telemetry | TargetState | PoseFixes | RadioStats | Impair

_CODE = {float: "d", int: "q", bool: "?"}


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

    def encode(self, msg: Any) -> bytes:
        vals = [getattr(msg, n) for n in self.names]
        if self.tail is None:
            return self.head.pack(VERSION, self.cls.TYPE, *vals)
        recs = vals.pop()
        return self.head.pack(VERSION, self.cls.TYPE, *vals, len(recs)) + b"".join(self.rec.pack(*r) for r in recs)

    def decode(self, data: bytes) -> Any:
        n = self.head.size
        if len(data) < n:
            raise DecodeError(f"{self.cls.__name__}: {len(data)} bytes, need at least {n}")
        try:
            vals = list(self.head.unpack_from(data))
        except struct.error as exc:
            raise DecodeError(str(exc)) from None
        if vals[0] != VERSION or vals[1] != self.cls.TYPE:
            raise DecodeError(f"{self.cls.__name__}: version/type {vals[0]}/{vals[1]}, expected {VERSION}/{self.cls.TYPE}")
        vals = vals[2:]
        for i in self.float_idx:
            if not math.isfinite(vals[i]):
                raise DecodeError(f"{self.cls.__name__}.{self.names[i]} is not finite")
        if self.tail is None:
            if len(data) != n:
                raise DecodeError(f"{self.cls.__name__}: {len(data)} bytes, expected {n}")
            return self.cls(*vals)
        count = vals.pop()
        if len(data) != n + count * self.rec.size:
            raise DecodeError(f"{self.cls.__name__}: length does not match {count} records")
        recs = tuple(self.rec.iter_unpack(data[n:])) if count else ()
        for r in recs:
            for i in self.rec_float_idx:
                if not math.isfinite(r[i]):
                    raise DecodeError(f"{self.cls.__name__}.{self.tail} holds a non-finite number")
        return self.cls(*vals, recs)


_CODECS = {cls: _Codec(cls) for cls in MESSAGE_TYPES}
_BY_ID = {cls.TYPE: _CODECS[cls] for cls in MESSAGE_TYPES}


def encode(msg: Message) -> bytes:
    return _CODECS[type(msg)].encode(msg)


def decode(data: bytes, expected: type | None = None) -> Message:
    """Decode any message (or only ``expected``); raises :class:`DecodeError`."""
    if len(data) < 2:
        raise DecodeError("payload shorter than the header")
    codec = _CODECS.get(expected) if expected is not None else _BY_ID.get(data[1])
    if codec is None:
        raise DecodeError(f"unknown message type {data[1]}")
    return codec.decode(bytes(data))
