"""Predefined target paths as pure functions of time.

Three kinds, chosen by the scenario's ``[target]`` table:

* **heading schedule**: constant speed, the heading switching at given times
  (Fig. 4.8: 0 until 15 s, then pi/4);
* **waypoints**: straight legs between points at constant speed, stopping at the last;
* **weaving** (Fig. 2.6, ``speed_wave_mps`` or ``turn_wave_radps`` non-zero): speed
  ``V(t) = V_0 + A sin(W t)`` and turn rate ``B sin(W t)``, so the heading is
  ``heading_rad + (B / W)(1 - cos(W t))`` in closed form; the position, the integral of
  ``V(t) [cos, sin](heading(t))``, has none and is integrated by Gauss-Legendre quadrature
  over whole seconds (cached, so a long run costs one segment per second) plus the last
  partial second: a pure function of ``t``, the same in every process.
"""

from __future__ import annotations

import math

from fleet.scenario import TargetSpec

WAVE_SEGMENT_S = 1.0
# 8-point Gauss-Legendre nodes and weights on [-1, 1]: exact for polynomials of degree 15;
# over one second of a path whose speed and turn rate vary at ~0.1 rad/s the error is at
# the level of float rounding
_GL = (
    (-0.9602898564975363, 0.10122853629037626),
    (-0.7966664774136267, 0.22238103445337448),
    (-0.525532409916329, 0.31370664587788727),
    (-0.18343464249564978, 0.362683783378362),
    (0.18343464249564978, 0.362683783378362),
    (0.525532409916329, 0.31370664587788727),
    (0.7966664774136267, 0.22238103445337448),
    (0.9602898564975363, 0.10122853629037626),
)


def weaving(spec: TargetSpec) -> bool:
    """True for the weaving path of Fig. 2.6."""
    return bool(spec.speed_wave_mps or spec.turn_wave_radps)


def _wave_heading(spec: TargetSpec, t: float) -> float:
    return spec.heading_rad + spec.turn_wave_radps / spec.wave_radps * (1.0 - math.cos(spec.wave_radps * t))


def _wave_speed(spec: TargetSpec, t: float) -> float:
    return spec.speed_mps + spec.speed_wave_mps * math.sin(spec.wave_radps * t)


def _wave_leg(spec: TargetSpec, a: float, b: float) -> tuple[float, float]:
    """The displacement over ``[a, b]`` (Gauss-Legendre)."""
    half, mid = 0.5 * (b - a), 0.5 * (a + b)
    dx = dy = 0.0
    for x, w in _GL:
        t = mid + half * x
        v, th = _wave_speed(spec, t), _wave_heading(spec, t)
        dx += w * v * math.cos(th)
        dy += w * v * math.sin(th)
    return half * dx, half * dy


_WAVE_POINTS: dict[TargetSpec, list[tuple[float, float]]] = {}  # positions at whole segments


def _wave_at(spec: TargetSpec, t: float) -> tuple[float, float]:
    """The position at ``t``: whole segments from the cache (extended as needed), then the rest."""
    pts = _WAVE_POINTS.setdefault(spec, [spec.start_xy_m])
    n = int(t // WAVE_SEGMENT_S)
    while len(pts) <= n:
        j = len(pts) - 1
        dx, dy = _wave_leg(spec, j * WAVE_SEGMENT_S, (j + 1) * WAVE_SEGMENT_S)
        pts.append((pts[j][0] + dx, pts[j][1] + dy))
    x, y = pts[n]
    dx, dy = _wave_leg(spec, n * WAVE_SEGMENT_S, t)
    return x + dx, y + dy


def rates_at(spec: TargetSpec, t: float) -> tuple[float, float]:
    """``(speed rate, turn rate)`` of the target at ``t``: non-zero only on a weaving path
    (the other kinds move at constant speed and turn only at instants)."""
    if not weaving(spec):
        return 0.0, 0.0
    w = spec.wave_radps
    return spec.speed_wave_mps * w * math.cos(w * t), spec.turn_wave_radps * math.sin(w * t)


def state_at(spec: TargetSpec, t: float) -> tuple[float, float, float, float]:
    """``(x, y, heading, speed)`` of the target at time ``t`` (closed form)."""
    if weaving(spec):
        t = max(t, 0.0)
        return (*_wave_at(spec, t), _wave_heading(spec, t), _wave_speed(spec, t))
    x, y = spec.start_xy_m
    v = spec.speed_mps
    if spec.waypoints_m:
        th = spec.heading_rad
        remaining = v * t
        for wx, wy in spec.waypoints_m:
            leg = math.hypot(wx - x, wy - y)
            if leg > 0:
                th = math.atan2(wy - y, wx - x)
            if remaining <= leg:
                f = remaining / leg if leg > 0 else 0.0
                return x + f * (wx - x), y + f * (wy - y), th, v
            remaining -= leg
            x, y = wx, wy
        return x, y, th, 0.0
    th = spec.heading_rad
    t_prev = 0.0
    for t_switch, heading in sorted(spec.heading_schedule):
        if t_switch >= t:
            break
        x += v * math.cos(th) * (t_switch - t_prev)
        y += v * math.sin(th) * (t_switch - t_prev)
        th, t_prev = heading, t_switch
    x += v * math.cos(th) * (t - t_prev)
    y += v * math.sin(th) * (t - t_prev)
    return x, y, th, v
