"""Emulated robot hardware: unicycle with unknown velocity channels, eq. (4.1).

v(s) = G_v(s) (u_v(s) + z_v(s)),  w(s) = G_w(s) (u_w(s) + z_w(s)),  G(s) = b / (s + a)

with z(t, x) = state_gain sin(freq t + phase) x + offset cos(freq t + phase), which covers
the thesis's z_v = sin(0.1 t) v and z_w = cos(0.1 t) (Section 4.4). ``a = 0, b = 1`` is the
ideal integrator of Fig. 4.5(a). Each channel output saturates at its limit.

Discretisation: each channel is solved exactly for the control held over the step ``h``
(the controller's zero-order hold) with the disturbance at the step's midpoint; the pose is advanced along the arc of the step's *mean* speed and turn rate, which is
second-order accurate in ``h`` (``tests/test_plant.py`` measures the order).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import NamedTuple

from fleet.control.unicycle import arc


@dataclass(frozen=True)
class Disturbance:
    state_gain: float = 0.0
    offset: float = 0.0
    freq_rps: float = 0.0
    phase_rad: float = 0.0

    def __call__(self, t: float, x: float) -> float:
        ph = self.freq_rps * t + self.phase_rad
        return self.state_gain * math.sin(ph) * x + self.offset * math.cos(ph)


@dataclass(frozen=True)
class Channel:
    """One velocity channel b/(s+a) with disturbance and output limit, discretised at h.

    Beyond (4.1), for stress tests of the inner loops: ``lag_s`` puts an actuator lag
    1/(lag_s s + 1) before the channel (a second-order channel the L1 design does not
    model), and from ``gain_change_at_s`` on the gain is ``b * gain_factor`` (a failing
    motor, a payload). Their defaults leave (4.1) as it is.
    """

    a: float
    b: float
    limit: float
    disturbance: Disturbance
    h: float
    lag_s: float = 0.0
    gain_change_at_s: float = math.inf
    gain_factor: float = 1.0

    @functools.cached_property
    def _decay(self) -> tuple[float, float, float]:
        """``exp(-a h)``, ``1 - exp(-a h)`` and ``a h``: the same every step."""
        alpha = math.exp(-self.a * self.h)
        return alpha, 1.0 - alpha, self.a * self.h

    def actuate(self, ua: float, u: float) -> tuple[float, float]:
        """The actuator lag over one step with ``u`` held: ``(ua_next, ua_mean_over_step)``."""
        if self.lag_s <= 0.0:
            return u, u
        alpha = math.exp(-self.h / self.lag_s)
        return u + (ua - u) * alpha, u + (ua - u) * (1.0 - alpha) * self.lag_s / self.h

    def step(self, x: float, u: float, t: float) -> tuple[float, float]:
        """Return ``(x_next, x_mean_over_step)`` for input ``u`` held over ``[t, t+h]``.

        The disturbance is taken at the step's midpoint (time and predicted state), which
        keeps the scheme second-order for a time- and state-dependent z(t, x).
        """
        h, a, d = self.h, self.a, self.disturbance
        b = self.b * self.gain_factor if t >= self.gain_change_at_s else self.b
        f = u + d(t, x)
        if d.state_gain or d.freq_rps:
            f = u + d(t + 0.5 * h, x + 0.5 * h * (b * f - a * x))
        if a * h < 1e-12:
            nxt = x + b * f * h
            mean = x + 0.5 * b * f * h
        else:
            ss = b / a * f
            alpha, rest, ah = self._decay
            nxt = ss + (x - ss) * alpha
            mean = ss + (x - ss) * rest / ah
        lim = self.limit
        return min(max(nxt, -lim), lim), min(max(mean, -lim), lim)


class PlantState(NamedTuple):
    x: float
    y: float
    theta: float
    v: float = 0.0
    w: float = 0.0
    ua_v: float = 0.0  # actuator outputs (with an actuator lag; else unused)
    ua_w: float = 0.0


@dataclass(frozen=True)
class Plant:
    v: Channel
    w: Channel

    def step(self, s: PlantState, u_v: float, u_w: float, t: float) -> PlantState:
        cv, cw = self.v, self.w
        ua_v, uv = cv.actuate(s.ua_v, u_v) if cv.lag_s > 0.0 else (u_v, u_v)
        ua_w, uw = cw.actuate(s.ua_w, u_w) if cw.lag_s > 0.0 else (u_w, u_w)
        v1, vm = cv.step(s.v, uv, t)
        w1, wm = cw.step(s.w, uw, t)
        x, y, th = arc(s.x, s.y, s.theta, vm, wm, self.v.h)
        return PlantState(x, y, th, v1, w1, ua_v, ua_w)

    def track(self, s: PlantState, v_c: float, w_c: float) -> PlantState:
        """Ideal velocity tracking (v = v_c, w = w_c within the limits): the Lemma 2 setting."""
        v = min(max(v_c, -self.v.limit), self.v.limit)
        w = min(max(w_c, -self.w.limit), self.w.limit)
        x, y, th = arc(s.x, s.y, s.theta, v, w, self.v.h)
        return PlantState(x, y, th, v, w)
