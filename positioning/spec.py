"""Scenario parameters of the positioning service (the ``[positioning]`` table)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class PositioningSpec:
    rate_hz: float = 20.0
    latency_s: float = 0.05
    pos_noise_m: float = 0.0
    heading_noise_rad: float = 0.0


def validate_positioning(p: PositioningSpec, error: type[Exception]) -> None:
    """Raise ``error`` with a one-line message for out-of-range values."""
    if not (p.rate_hz > 0 and p.latency_s >= 0):
        raise error("positioning: need rate_hz > 0 and latency_s >= 0")
    if not (p.pos_noise_m >= 0 and p.heading_noise_rad >= 0):
        raise error("positioning noise must be >= 0")
