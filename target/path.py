"""Predefined target paths as pure functions of time.

Two kinds, chosen by the scenario's ``[target]`` table:

* **heading schedule**: constant speed, the heading switching at given times
  (Fig. 4.8: 0 until 15 s, then pi/4);
* **waypoints**: straight legs between points at constant speed, stopping at the last.
"""

from __future__ import annotations

import math

from fleet.scenario import TargetSpec


def state_at(spec: TargetSpec, t: float) -> tuple[float, float, float, float]:
    """``(x, y, heading, speed)`` of the target at time ``t`` (closed form)."""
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
