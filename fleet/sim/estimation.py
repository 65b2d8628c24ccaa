"""Robot pose estimate: wheel odometry corrected by delayed camera fixes.

Propagation, every onboard step: the robot integrates its own odometry (measured v, w:
the true wheel speeds through the robot's calibration error, ``odo_*`` below) along exact
arcs (4.2). The raw odometry pose ``O`` is never corrected; the estimate is
``E = C o O`` with ``C`` a rigid correction (an SE(2) transform) that each fix updates.

Correction, a fix captured at ``t_c`` and received later: the estimate *at* ``t_c`` is
``C o O(t_c)``, ``O(t_c)`` read from a short odometry history (interpolated inside the
step that contains ``t_c``). The fix is blended into it; the corrected pose at ``t_c`` is
carried to the present by replaying the odometry recorded since. Replaying arcs from a
moved start pose moves the whole replayed path rigidly, so the replay is exactly the
new ``C = E'(t_c) o O(t_c)^-1`` applied to ``O(now)``: constant cost, whatever the latency.
Without latency compensation the innovation is taken against the current estimate,
which is biased by the motion during the latency.

Blending, two kinds:

* **complementary**: fixed gains, ``E' = E + diag(g_p, g_p, g_theta) (z - E)``;
* **kalman**: an extended Kalman filter on (x, y, theta). Odometry noise enters as
  random walks (variance per metre driven, per radian turned, per second), propagated
  with the unicycle Jacobian ``F = [[1, 0, -dy], [0, 1, dx], [0, 0, 1]]``,
  ``P <- F P F' + Q``; a fix ``z`` with reported noise ``R`` gives ``K = P (P + R)^-1``,
  ``E' = E + K (z - E)``, ``P <- P - K P``. ``P`` is that of the present (slightly larger
  than at ``t_c``, a conservative approximation). A fix whose Mahalanobis distance
  exceeds ``gate_sigma`` (a marker mix-up) is rejected; ``reacquire_after`` rejections in
  a row mean the estimate itself has drifted (a long outage with odometry worse than
  modelled): the filter then restarts on the fix.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass
from typing import Any, NamedTuple

from fleet.control.unicycle import arc, wrap


@dataclass(frozen=True)
class EstimatorParams:
    pos_gain: float
    heading_gain: float
    compensate_latency: bool = True
    history_s: float = 0.5
    kalman: bool = False
    gate_sigma: float = 5.0
    reacquire_after: int = 5
    q_dist: float = 0.01**2  # m^2 per m driven (along-track, applied isotropically)
    q_turn: float = 0.02**2  # rad^2 per rad turned
    q_drift: float = 0.01**2  # rad^2 per m driven
    q_walk_pos: float = 0.001**2  # m^2 per s
    q_walk_th: float = 0.002**2  # rad^2 per s
    r_floor_pos: float = 0.0005**2  # a fix's variance is never below this
    r_floor_th: float = 0.001**2
    p0_pos: float = 0.005**2  # initial variance (the surveyed start)
    p0_th: float = 0.01**2
    # the robot's odometry calibration error (emulated hardware; the filter does not know it)
    odo_speed_scale: float = 1.0
    odo_turn_scale: float = 1.0
    odo_turn_bias_rps: float = 0.0


class Odo(NamedTuple):
    t: float  # time at the start of the step
    x: float  # raw odometry pose at the start of the step
    y: float
    th: float
    v: float  # measured speed and turn rate over the step
    w: float
    h: float


Cov = tuple[float, float, float, float, float, float]  # (xx, xy, xt, yy, yt, tt)


class EstState(NamedTuple):
    t: float
    x: float  # the estimate E = C o O
    y: float
    th: float
    ox: float = 0.0  # raw odometry pose O
    oy: float = 0.0
    oth: float = 0.0
    cx: float = 0.0  # correction C (translation, rotation and its cos/sin)
    cy: float = 0.0
    cth: float = 0.0
    cc: float = 1.0
    cs: float = 0.0
    p: Cov = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    history: tuple[Odo, ...] = ()
    last_fix_t: float = -math.inf  # capture time of the newest fix used
    rejected: int = 0  # fixes rejected in a row


def init(t: float, x: float, y: float, th: float, p: EstimatorParams | None = None) -> EstState:
    """The estimate at a known starting pose (odometry starts there, no correction yet)."""
    pp, pt = (p.p0_pos, p.p0_th) if p is not None else (0.0, 0.0)
    return EstState(t, x, y, th, x, y, th, p=(pp, 0.0, 0.0, pp, 0.0, pt))


def sigma(s: EstState) -> tuple[float, float]:
    """The filter's own standard deviations: position (RMS of x and y) and heading."""
    return math.sqrt(max(0.0, 0.5 * (s.p[0] + s.p[3]))), math.sqrt(max(0.0, s.p[5]))


def propagate(s: EstState, v: float, w: float, h: float, p: EstimatorParams) -> EstState:
    """Dead-reckon one step of odometry (wheel speeds ``v``, ``w`` over ``h``)."""
    vm = v * p.odo_speed_scale
    wm = w * p.odo_turn_scale + p.odo_turn_bias_rps
    ox, oy, oth = arc(s.ox, s.oy, s.oth, vm, wm, h)
    cc, cs = s.cc, s.cs
    x = s.cx + cc * ox - cs * oy
    y = s.cy + cs * ox + cc * oy
    cov = s.p
    if p.kalman:
        a, b = s.y - y, x - s.x  # dx_new/dtheta = -dy, dy_new/dtheta = dx
        pxx, pxy, pxt, pyy, pyt, ptt = cov
        ds = abs(vm) * h
        qp = p.q_dist * ds + p.q_walk_pos * h
        qt = p.q_turn * abs(wm) * h + p.q_drift * ds + p.q_walk_th * h
        cov = (
            pxx + 2 * a * pxt + a * a * ptt + qp,
            pxy + a * pyt + b * pxt + a * b * ptt,
            pxt + a * ptt,
            pyy + 2 * b * pyt + b * b * ptt + qp,
            pyt + b * ptt,
            ptt + qt,
        )
    hist = extend_history(s.history, [Odo(s.t, s.ox, s.oy, s.oth, vm, wm, h)], p.history_s)
    return EstState(s.t + h, x, y, s.cth + oth, ox, oy, oth, s.cx, s.cy, s.cth, cc, cs, cov, hist, s.last_fix_t, s.rejected)


def extend_history(history: tuple[Odo, ...], records: list[Odo], history_s: float) -> tuple[Odo, ...]:
    """The odometry history with ``records`` appended one step at a time: each record goes
    on the end and, after it, the oldest goes if it starts more than ``history_s`` before the
    record does (:func:`propagate` adds one a step; a compiled loop a tick's at once)."""
    hist, first = history + tuple(records), 0
    for rec in records:  # hist[first] is among those on when rec went on: at most one goes a step
        if hist[first].t < rec.t - history_s:
            first += 1
    return hist[first:]


def odometry_at(s: EstState, t: float) -> tuple[float, float, float] | None:
    """The raw odometry pose at time ``t`` (None if older than the history)."""
    if t >= s.t:
        return s.ox, s.oy, s.oth
    i = bisect.bisect_right(s.history, t + 1e-12, key=lambda o: o.t) - 1
    if i < 0:
        return None
    o = s.history[i]
    return arc(o.x, o.y, o.th, o.v, o.w, min(t - o.t, o.h))


def _inv3(a: float, b: float, c: float, d: float, e: float, f: float) -> Cov:
    """Inverse of the symmetric matrix [[a, b, c], [b, d, e], [c, e, f]] as (xx, xy, xt, yy, yt, tt)."""
    A, B, C = d * f - e * e, c * e - b * f, b * e - c * d
    det = a * A + b * B + c * C
    return (A / det, B / det, C / det, (a * f - c * c) / det, (b * c - a * e) / det, (a * d - b * b) / det)


def _mul(m: Cov, v: tuple[float, float, float]) -> tuple[float, float, float]:
    xx, xy, xt, yy, yt, tt = m
    return (xx * v[0] + xy * v[1] + xt * v[2], xy * v[0] + yy * v[1] + yt * v[2], xt * v[0] + yt * v[1] + tt * v[2])


def correct(
    s: EstState,
    t_c: float,
    fx: float,
    fy: float,
    fth: float,
    p: EstimatorParams,
    sigma_pos: float = 0.0,
    sigma_theta: float = 0.0,
) -> EstState:
    """Blend a fix captured at ``t_c`` (with its reported noise) into the estimate."""
    if t_c <= s.last_fix_t:
        return s  # older than one already used
    if p.compensate_latency:
        o = odometry_at(s, t_c)
        if o is None:
            return s  # older than the odometry history
        ox, oy, oth = o
        ex, ey, eth = s.cx + s.cc * ox - s.cs * oy, s.cy + s.cs * ox + s.cc * oy, s.cth + oth
    else:
        ox, oy, oth, ex, ey, eth = s.ox, s.oy, s.oth, s.x, s.y, s.th
    nu = (fx - ex, fy - ey, wrap(fth - eth))
    rp = max(sigma_pos * sigma_pos, p.r_floor_pos)
    rt = max(sigma_theta * sigma_theta, p.r_floor_th)
    pxx, pxy, pxt, pyy, pyt, ptt = s.p
    rejected = 0
    if p.kalman:
        si = _inv3(pxx + rp, pxy, pxt, pyy + rp, pyt, ptt + rt)
        w = _mul(si, nu)
        if p.gate_sigma > 0 and nu[0] * w[0] + nu[1] * w[1] + nu[2] * w[2] > p.gate_sigma**2:
            if s.rejected + 1 < p.reacquire_after:
                return s._replace(rejected=s.rejected + 1)
            ex, ey, eth = fx, fy, eth + nu[2]  # re-acquire: restart on the fix
            cov: Cov = (rp, 0.0, 0.0, rp, 0.0, rt)
        else:
            d = _mul(s.p, w)  # K nu = P S^-1 nu
            ex, ey, eth = ex + d[0], ey + d[1], eth + d[2]
            # P - P S^-1 P, column by column
            c0 = _mul(si, (pxx, pxy, pxt))
            c1 = _mul(si, (pxy, pyy, pyt))
            c2 = _mul(si, (pxt, pyt, ptt))
            cov = (
                pxx - (pxx * c0[0] + pxy * c0[1] + pxt * c0[2]),
                pxy - (pxx * c1[0] + pxy * c1[1] + pxt * c1[2]),
                pxt - (pxx * c2[0] + pxy * c2[1] + pxt * c2[2]),
                pyy - (pxy * c1[0] + pyy * c1[1] + pyt * c1[2]),
                pyt - (pxy * c2[0] + pyy * c2[1] + pyt * c2[2]),
                ptt - (pxt * c2[0] + pyt * c2[1] + ptt * c2[2]),
            )
    else:
        g, gt = p.pos_gain, p.heading_gain
        ex, ey, eth = ex + g * nu[0], ey + g * nu[1], eth + gt * nu[2]
        a, b = 1.0 - g, 1.0 - gt  # Joseph form with the fixed gain
        cov = (
            a * a * pxx + g * g * rp,
            a * a * pxy,
            a * b * pxt,
            a * a * pyy + g * g * rp,
            a * b * pyt,
            b * b * ptt + gt * gt * rt,
        )
    cth = eth - oth
    cc, cs = math.cos(cth), math.sin(cth)
    cx, cy = ex - (cc * ox - cs * oy), ey - (cs * ox + cc * oy)
    x, y = cx + cc * s.ox - cs * s.oy, cy + cs * s.ox + cc * s.oy
    return EstState(s.t, x, y, cth + s.oth, s.ox, s.oy, s.oth, cx, cy, cth, cc, cs, cov, s.history, t_c, rejected)


def apply_fix(s: EstState, f: Any, p: EstimatorParams) -> EstState:
    """Use a fix of the positioning service (:class:`fleet.wire.messages.PoseFix`)."""
    return correct(s, f.capture_t_s, f.x, f.y, f.theta, p, f.sigma_pos_m, f.sigma_theta_rad)
