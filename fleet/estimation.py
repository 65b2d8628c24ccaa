"""Robot pose estimate: odometry dead reckoning corrected by delayed camera fixes.

A complementary filter with latency compensation. The estimate is propagated every
onboard step from the robot's own wheel odometry (measured v, w). A fix captured at
``t_c`` and received later is compared with the estimate *at t_c* (kept in a short
history); the corrected pose at ``t_c`` is then carried to the present by replaying the
odometry recorded since (exact arcs). Without compensation the innovation is taken
against the current estimate, which is biased by the motion during the latency.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

from fleet.control.unicycle import arc, wrap


@dataclass(frozen=True)
class EstimatorParams:
    pos_gain: float
    heading_gain: float
    compensate_latency: bool = True
    history_s: float = 0.5


class Odo(NamedTuple):
    t: float  # time at the start of the step
    x: float  # estimate at the start of the step
    y: float
    th: float
    v: float
    w: float
    h: float


class EstState(NamedTuple):
    t: float
    x: float
    y: float
    th: float
    history: tuple[Odo, ...] = ()
    last_fix_t: float = -math.inf


def init(t: float, x: float, y: float, th: float) -> EstState:
    return EstState(t, x, y, th)


def propagate(s: EstState, v: float, w: float, h: float, p: EstimatorParams) -> EstState:
    """Dead-reckon one step of odometry."""
    x, y, th = arc(s.x, s.y, s.th, v, w, h)
    hist = s.history + (Odo(s.t, s.x, s.y, s.th, v, w, h),)
    if hist[0].t < s.t - p.history_s:
        hist = hist[1:]
    return s._replace(t=s.t + h, x=x, y=y, th=th, history=hist)


def correct(s: EstState, t_c: float, fx: float, fy: float, fth: float, p: EstimatorParams) -> EstState:
    """Blend a fix captured at ``t_c`` into the estimate."""
    if t_c <= s.last_fix_t:
        return s  # older than one already used
    hist = s.history
    i = len(hist)
    if p.compensate_latency:
        # first recorded step that starts at or after the capture time (search from the end)
        while i > 0 and hist[i - 1].t >= t_c - 1e-9:
            i -= 1
    if i < len(hist):
        bx, by, bth = hist[i].x, hist[i].y, hist[i].th
    else:
        bx, by, bth = s.x, s.y, s.th
    x = bx + p.pos_gain * (fx - bx)
    y = by + p.pos_gain * (fy - by)
    th = bth + p.heading_gain * wrap(fth - bth)
    replay = []
    for o in hist[i:]:
        replay.append(o._replace(x=x, y=y, th=th))
        x, y, th = arc(x, y, th, o.v, o.w, o.h)
    return s._replace(x=x, y=y, th=th, history=hist[:i] + tuple(replay), last_fix_t=t_c)
