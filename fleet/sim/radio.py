"""Emulated radio medium, decided on the receiving side (pure functions).

For each message that reaches a receiver the radio decides, in this order:
1. **range gate** on the *physical* distance between sender and receiver at send time
   (the sender's true position rides in the message's emulation header);
2. **loss**: Bernoulli (``burst_len == 1``) or Gilbert-Elliott bursts: a two-state chain per
   link, all messages lost in the bad state, mean bad-run length ``burst_len`` and
   long-run loss ``loss``: P(bad->good) = 1/L, P(good->bad) = loss / (L (1 - loss));
3. **latency** ``latency_ms`` plus jitter uniform in ``[-jitter_ms, +jitter_ms]`` (>= 0).

Random numbers are counter-based: a hash of (seed, stream, src, dst, seq). A decision
therefore depends only on *which* message it is, never on arrival order or on what
other links did, so the in-process and Zenoh transports agree bit for bit.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any, NamedTuple

from fleet.sim import streams
from fleet.wire.messages import IMPAIRMENTS

_M64 = (1 << 64) - 1


def _mix(z: int) -> int:
    z = (z + 0x9E3779B97F4A7C15) & _M64
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & _M64
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & _M64
    return z ^ (z >> 31)


def uniform(seed: int, stream: int, src: int, dst: int, seq: int) -> float:
    """A uniform number in [0, 1) that is a pure function of its arguments (splitmix64)."""
    z = _mix(seed & _M64)
    for part in (stream, src, dst, seq):
        z = _mix(z ^ (part & _M64))
    return (z >> 11) * (1.0 / (1 << 53))


@dataclass(frozen=True)
class Link:
    """Override for messages from ``src`` to ``dst`` (-1 matches any robot)."""

    src: int
    dst: int
    loss: float
    latency_ms: float


@dataclass(frozen=True)
class RadioParams:
    range_m: float = 8.0
    loss: float = 0.0
    burst_len: float = 1.0
    latency_ms: float = 0.0
    jitter_ms: float = 0.0
    links: tuple[Link, ...] = ()

    @classmethod
    def of(cls, spec: Any) -> "RadioParams":
        """The radio of a scenario's ``[radio]`` table (:class:`fleet.scenario.RadioSpec`)."""
        return cls(
            spec.range_m,
            spec.loss,
            spec.burst_len,
            spec.latency_ms,
            spec.jitter_ms,
            tuple(Link(ln.src, ln.dst, ln.loss, ln.latency_ms) for ln in spec.links),
        )

    def updated(self, change: Any) -> "RadioParams":
        """Apply a live change (an :class:`fleet.wire.messages.Impair`, whose fields are
        :data:`fleet.wire.messages.IMPAIRMENTS`); negative values leave a setting as it is."""
        new = {k: v for k in IMPAIRMENTS if (v := getattr(change, k)) >= 0}
        return replace(self, **new)

    def with_link(self, a: int, b: int, loss: float, latency_ms: float) -> "RadioParams":
        """A live override of the link between robots ``a`` and ``b``, both ways (it goes
        first; a negative value: the radio's own); ignored if out of range."""
        if not (loss <= 1.0 and latency_ms <= 600_000.0):
            return self
        rest = tuple(ln for ln in self.links if {ln.src, ln.dst} != {a, b})
        return replace(self, links=(Link(a, b, loss, latency_ms), Link(b, a, loss, latency_ms), *rest))


class Verdict(NamedTuple):
    delivered: bool
    cause: str  # "ok" | "range" | "loss"
    latency_s: float
    bad: bool  # Gilbert-Elliott state of the link after this message


def decide(p: RadioParams, seed: int, src: int, dst: int, seq: int, distance_m: float, bad: bool) -> Verdict:
    """The fate of message ``seq`` from ``src`` on its way to ``dst``."""
    if distance_m > p.range_m:
        return Verdict(False, "range", 0.0, bad)
    loss, latency_ms = p.loss, p.latency_ms
    for ln in p.links:
        if ln.src in (-1, src) and ln.dst in (-1, dst):
            loss = ln.loss if ln.loss >= 0.0 else loss
            latency_ms = ln.latency_ms if ln.latency_ms >= 0.0 else latency_ms
            break
    if loss <= 0.0:  # no draw: a draw depends on which message it is, not on how many came before
        lost = False
    elif p.burst_len <= 1.0:
        lost = uniform(seed, streams.RADIO_LOSS, src, dst, seq) < loss
    else:
        u = uniform(seed, streams.RADIO_LOSS, src, dst, seq)
        if bad:
            bad = u >= 1.0 / p.burst_len
        else:
            bad = u < loss / (p.burst_len * (1.0 - loss)) if loss < 1.0 else True
        lost = bad
    if lost:
        return Verdict(False, "loss", 0.0, bad)
    lat = latency_ms
    if p.jitter_ms > 0.0:
        lat += p.jitter_ms * (2.0 * uniform(seed, streams.RADIO_JITTER, src, dst, seq) - 1.0)
    return Verdict(True, "ok", max(lat, 0.0) * 1e-3, bad)
