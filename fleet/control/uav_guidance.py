"""Vision-based orbit guidance for small UAVs, Chapter 2, eqs. (2.16)-(2.32).

All laws are pure functions of the relative angles of :mod:`fleet.sim.uav` (``eta``,
``eta_r``, the phase ``theta``), speeds and gains. Signs are re-derived from the
Lyapunov arguments (the extracted text lost every minus sign):

* (2.16) ``psi' = -k eta + (V_g/rho_d) cos eta``. With (2.15a), ``eta' = psi' - (V_g/rho)
  cos eta``, only ``-k eta`` gives the closed loop (2.17a),
  ``eta' = -k eta + V_g (1/rho_d - 1/rho) cos eta``, ``rho' = -V_g sin eta``, and the
  Lyapunov function (2.18) ``V = 1 - (rho/rho_d) exp(1 - rho/rho_d) cos eta`` with
  ``V' = -k (rho/rho_d) exp(1 - rho/rho_d) eta sin eta <= 0`` (Theorem 2). ``V`` is
  continuous and periodic in ``eta``, and ``eta sin eta >= 0`` on the wrapped interval
  ``(-pi, pi]``, so V does not increase even when ``eta`` wraps through +-pi.
* (2.24)-(2.25) ``psi' = (-k eta_r + (V_r/rho_d) cos eta_r) / m``. Differentiating
  ``V_r = V_g - V_t`` (constant V_t, constant |V_g|) and projecting on the normal of V_r
  gives ``V_r psi_r' = V_g cos(psi - psi_r) psi'``, i.e. ``m = (V_g . V_r) / |V_r|^2``.
  The text's ``m = sqrt(V_g^2 V_r^2 - |V_g x V_t|^2) / V_r^2`` is its absolute value,
  equal to it whenever ``V_g > V_t`` (then ``V_g . V_r = V_g^2 - V_g . V_t > 0``).
* (2.28)-(2.29): differentiating the components of (2.19) and eliminating ``V_r'`` gives
  ``V_g' sin(psi - psi_r) + V_g psi' cos(psi - psi_r)
  = V_r psi_r' + V_t' sin(psi_t - psi_r) + V_t psi_t' cos(psi_t - psi_r)``; (2.29a)
  balances the turn-rate terms and (2.29b) the acceleration terms. Since
  ``V_g sin(psi - psi_r) = V_t sin(psi_t - psi_r)`` (cross (2.19) with V_r), (2.29b) is
  ``V_g' = V_g V_t' / V_t``: the law keeps V_g / V_t constant, so the target's speed
  must stay away from zero (the text's profile ``V_t = sin(t/1)`` cannot be literal;
  the tests use ``V_t = 10 + 2 sin(t/10)`` m/s, ``psi_t' = 0.1 sin(t/10)`` rad/s).
* (2.32) cooperative phase keeping: ``omega_i = -k1 eta_i + (V_gi/rho_di) cos eta_i
  - k2 sin(sum_j (theta_i - theta_j - theta_dij))``. A UAV ahead of its slot
  (positive sum) turns less, eta goes negative, the orbit widens (rho' = -V sin eta > 0)
  and the phase rate ``theta' = V cos eta / rho`` drops; the minus sign is confirmed by
  simulation (tests/test_ch2_guidance.py: with ``+k2`` the phases do not converge).

Values (Section 2.6): ``k = 1`` (1/s); single UAV ``V_g = 30 m/s``, ``rho_d = 300 m``
(text "3m/s", "3m"; see :mod:`fleet.sim.uav` for the choice of scale). The linearised
loop (2.17) is ``s^2 + k s + (V_g/rho_d)^2``: with an orbit rate of 0.1 rad/s its slow
pole is at -0.01 /s, so from rho(0) = 1100 m the range settles (1 %) in about 800 s.

Cooperative case, text "V_g1 = V_g2 = 5, V_g3 = 6 m/s, rho_d1 = rho_d2 = 1,
rho_d3 = 12 m". Assumption 1 (one orbit rate V_i/rho_di for all i) forces
rho_d3/rho_d1 = V_g3/V_g1 = 6/5, so the radii are 10/12 or 100/120 (not 1/12), but leaves
the common scale open: orbit rate 0.5 rad/s (50 m/s on 100 m, or 5 m/s on 10 m, which fly
identically) or 0.05 rad/s (5 m/s on 100 m). Simulated with k1 = 1, k2 = 0.2 from random
starts, 0.5 rad/s brings all phase errors below 1 deg in 80-100 s (the range loop
``s^2 + k1 s + 0.25`` is critically damped), while at 0.05 rad/s they are still 15-70 deg
off after 1500 s: the coordination acts through ``eta ~ -(k2/k1) sin e`` and hence
through the slow range pole. **V_g = (50, 50, 60) m/s, rho_d = (100, 100, 120) m** here
(the unit tests); the scenario ``ch2-cooperative-3`` flies the same angles at a tenth of
the scale, 5 m/s on 10 m, a 14 deg bank where 50 m/s on 100 m needs 69 deg.
Desired phases ``theta_d21 = -theta_d12 = 45 deg``, ``theta_d32 = -theta_d23 = 90 deg``
(Assumption 2 restores the signs), ``k1 = 1`` /s, ``k2 = 0.2`` rad/s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from fleet.control.unicycle import wrap

# --------------------------------------------------------------------- Section 2.6 values
GAIN_PER_S = 1.0  # k
SPEED_MPS = 30.0  # V_g, text "3m/s"
DESIRED_RANGE_M = 300.0  # rho_d, text "3m"
COOP_SPEEDS_MPS = (50.0, 50.0, 60.0)  # V_g1, V_g2, V_g3
COOP_DESIRED_RANGES_M = (100.0, 100.0, 120.0)  # rho_d1, rho_d2, rho_d3 (Assumption 1: V/rho_d = 0.5)
COOP_PHASES_RAD = (0.0, math.radians(45.0), math.radians(135.0))  # theta_d21 = 45, theta_d32 = 90 deg
COOP_K1_PER_S = 1.0
COOP_K2_RADPS = 0.2


@dataclass(frozen=True)
class GuidanceParams:
    """Gain ``k`` of (2.16)/(2.25)/(2.29c) and desired horizontal range ``rho_d``."""

    gain_per_s: float = GAIN_PER_S
    desired_range_m: float = DESIRED_RANGE_M


@dataclass(frozen=True)
class CooperativeParams:
    """Gains of (2.32): ``k1`` on eta, ``k2`` on the phase coupling."""

    k1_per_s: float = COOP_K1_PER_S
    k2_radps: float = COOP_K2_RADPS


# --------------------------------------------------------------------------- static target


def static_target(eta_rad: float, speed_mps: float, p: GuidanceParams) -> float:
    """Turn rate ``psi' = -k eta + (V_g/rho_d) cos eta``  (2.16)."""
    return -p.gain_per_s * eta_rad + speed_mps / p.desired_range_m * math.cos(eta_rad)


def closed_loop_static(eta_rad: float, range_m: float, speed_mps: float, p: GuidanceParams) -> tuple[float, float]:
    """(eta', rho') of the closed loop (2.15) + (2.16), i.e. (2.17); also (2.26) with V_r."""
    eta_dot = -p.gain_per_s * eta_rad + speed_mps * (1.0 / p.desired_range_m - 1.0 / range_m) * math.cos(eta_rad)
    return eta_dot, -speed_mps * math.sin(eta_rad)  # (2.17a), (2.17b)


def lyapunov(eta_rad: float, range_m: float, desired_range_m: float) -> float:
    """``V = 1 - (rho/rho_d) exp(1 - rho/rho_d) cos eta``  (2.18); (2.27) with eta_r."""
    r = range_m / desired_range_m
    return 1.0 - r * math.exp(1.0 - r) * math.cos(eta_rad)


def lyapunov_rate(eta_rad: float, range_m: float, p: GuidanceParams) -> float:
    """``V' = -k (rho/rho_d) exp(1 - rho/rho_d) eta sin eta`` along (2.17) (Theorem 2)."""
    r = range_m / p.desired_range_m
    return -p.gain_per_s * r * math.exp(1.0 - r) * eta_rad * math.sin(eta_rad)


# ------------------------------------------------------------------ constant-velocity target


def turn_rate_ratio(speed_mps: float, heading_rad: float, target_vx_mps: float, target_vy_mps: float) -> float:
    """``m = psi_r'/psi' = (V_g . V_r) / |V_r|^2`` of (2.24), for constant V_t and |V_g|."""
    vx, vy = speed_mps * math.sin(heading_rad), speed_mps * math.cos(heading_rad)
    rx, ry = vx - target_vx_mps, vy - target_vy_mps
    return (vx * rx + vy * ry) / (rx * rx + ry * ry)


def constant_velocity_target(eta_r_rad: float, rel_speed_mps: float, m: float, p: GuidanceParams) -> float:
    """Turn rate ``psi' = (-k eta_r + (V_r/rho_d) cos eta_r) / m``  (2.25).

    Gives the closed loop (2.26), which is (2.17) with ``V_g -> V_r``, ``eta -> eta_r``.
    ``V_r``, ``eta_r`` and ``m`` come from the (estimated) target velocity.
    """
    return static_target(eta_r_rad, rel_speed_mps, p) / m


# ------------------------------------------------------------------- time-varying target


def time_varying_target(
    eta_r_rad: float,
    rel_speed_mps: float,
    rel_heading_rad: float,
    speed_mps: float,
    heading_rad: float,
    target_speed_mps: float,
    target_heading_rad: float,
    target_accel_mps2: float,
    target_turn_rate_radps: float,
    p: GuidanceParams,
) -> tuple[float, float]:
    """Turn rate and acceleration ``(psi', V_g')`` of (2.29).

    psi_r' = -k eta_r + (V_r/rho_d) cos eta_r                                     (2.29c)
    psi'   = (V_r psi_r' + V_t psi_t' cos(psi_t - psi_r)) / (V_g cos(psi - psi_r))  (2.29a)
    V_g'   = V_t' sin(psi_t - psi_r) / sin(psi - psi_r)                          (2.29b)

    (2.29b) is 0/0 when V_g, V_r and V_t are collinear; there it is evaluated through the
    identity ``V_g sin(psi - psi_r) = V_t sin(psi_t - psi_r)`` as ``V_g V_t' / V_t``.
    """
    psi_r_dot = static_target(eta_r_rad, rel_speed_mps, p)  # (2.29c)
    d_t = target_heading_rad - rel_heading_rad
    d_g = heading_rad - rel_heading_rad
    psi_dot = (rel_speed_mps * psi_r_dot + target_speed_mps * target_turn_rate_radps * math.cos(d_t)) / (
        speed_mps * math.cos(d_g)
    )  # (2.29a)
    s_g = math.sin(d_g)
    if abs(s_g) > 1e-6:
        v_dot = target_accel_mps2 * math.sin(d_t) / s_g  # (2.29b)
    elif target_speed_mps > 1e-9:
        v_dot = target_accel_mps2 * speed_mps / target_speed_mps
    else:
        v_dot = 0.0
    return psi_dot, v_dot


# ------------------------------------------------------------------ cooperative tracking


def string_neighbours(n: int) -> tuple[tuple[int, ...], ...]:
    """String topology of Section 2.5: i talks to i-1 and i+1."""
    return tuple(tuple(j for j in (i - 1, i + 1) if 0 <= j < n) for i in range(n))


def desired_offsets(phases_rad: tuple[float, ...]) -> tuple[tuple[float, ...], ...]:
    """``theta_dij = phi_i - phi_j`` from desired phases; antisymmetric (Assumption 2)."""
    return tuple(tuple(wrap(a - b) for b in phases_rad) for a in phases_rad)


def phase_error(
    i: int,
    thetas_rad: tuple[float, ...],
    neighbours: tuple[tuple[int, ...], ...],
    offsets_rad: tuple[tuple[float, ...], ...],
) -> float:
    """``sum_{j in N_i} (theta_i - theta_j - theta_dij)`` of (2.32), each term wrapped."""
    return sum(wrap(thetas_rad[i] - thetas_rad[j] - offsets_rad[i][j]) for j in neighbours[i])


def cooperative(eta_rad: float, speed_mps: float, desired_range_m: float, phase_error_rad: float, p: CooperativeParams) -> float:
    """Turn rate of UAV i: ``-k1 eta_i + (V_gi/rho_di) cos eta_i - k2 sin(e_i)``  (2.32)."""
    return -p.k1_per_s * eta_rad + speed_mps / desired_range_m * math.cos(eta_rad) - p.k2_radps * math.sin(phase_error_rad)


def assumption1_holds(speeds_mps: tuple[float, ...], desired_ranges_m: tuple[float, ...], rtol: float = 1e-9) -> bool:
    """Assumption 1: V_i / rho_di is the same for every UAV (a common orbit rate)."""
    rates = [v / r for v, r in zip(speeds_mps, desired_ranges_m)]
    return max(rates) - min(rates) <= rtol * max(abs(x) for x in rates)
