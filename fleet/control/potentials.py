"""Collision-avoidance and target potentials of Chapter 4, eqs. (4.4)-(4.6).

Every function is pure and scalar (plain ``float`` arithmetic: the fleet calls them
hundreds of thousands of times per run, where NumPy's per-call overhead dominates).
``z`` is a distance in metres. Each potential returns ``(value, slope)`` so callers can
form gradients without evaluating the branches twice.
"""

from __future__ import annotations

import math

INF = math.inf


def barrier(z: float, z_c: float, z_d: float) -> tuple[float, float]:
    """Log barrier shared by (4.5) and (4.6) on ``z_c < z < z_d``.

    ``V = log((z - z_c)/(z_d - z_c)) + (z_d - z_c)/(z - z_c) - 1``; ``V(z_d) = 0``,
    ``V'(z_d) = 0`` and ``V -> +inf`` as ``z -> z_c``.
    """
    if z <= z_c:
        return INF, -INF
    e = z - z_c
    w = z_d - z_c
    return math.log(e / w) + w / e - 1.0, 1.0 / e - w / (e * e)


def inter_agent(z: float, r_c: float, r_d: float, r_i: float, h: float) -> tuple[float, float]:
    """Inter-agent potential V_a, eq. (4.5).

    Barrier on ``(r_c, r_d)``, a sine rise of height ``h`` on ``[r_d, r_i)`` and the
    constant ``h`` from the interaction range ``r_i`` on. The seed text lost the factor
    of the sine; ``h/2 (1 + sin(pi (z - (r_i + r_d)/2) / (r_i - r_d)))`` is the only form
    that is 0 with zero slope at ``r_d`` and ``h`` with zero slope at ``r_i`` (C^1 joins).
    """
    if z < r_d:
        return barrier(z, r_c, r_d)
    if z < r_i:
        w = r_i - r_d
        phase = math.pi * (z - 0.5 * (r_i + r_d)) / w
        return 0.5 * h * (1.0 + math.sin(phase)), 0.5 * h * math.pi / w * math.cos(phase)
    return h, 0.0


def target(z: float, R_c: float, R_d: float) -> tuple[float, float]:
    """Agent-target potential V_t, eq. (4.6).

    Barrier on ``(R_c, R_d)``; ``-(z - R_d) + (z - R_d + 1) log(z - R_d + 1)`` beyond,
    whose slope ``log(z - R_d + 1)`` is 0 at ``R_d`` and grows like log(distance).
    """
    if z < R_d:
        return barrier(z, R_c, R_d)
    u = z - R_d + 1.0
    return -(z - R_d) + u * math.log(u), math.log(u)


def gradient(
    x: float,
    y: float,
    neighbours: list[tuple[float, float]],
    target_xy: tuple[float, float],
    r_c: float,
    r_d: float,
    r_i: float,
    h: float,
    R_c: float,
    R_d: float,
) -> tuple[float, float, float]:
    """Gradient of the collective potential V_i, eq. (4.4), at simulator ``(x, y)``.

    Returns ``(dV/dx, dV/dy, min_distance_to_neighbours)``. Only neighbours closer than
    ``r_i`` contribute (V_a is constant beyond). A neighbour at or inside ``r_c`` gives an
    infinite slope; it is capped to a large finite value pointing away so the caller's
    saturations still produce a defined command.
    """
    gx = gy = 0.0
    dmin = INF
    for nx, ny in neighbours:
        dx = x - nx
        dy = y - ny
        d = math.hypot(dx, dy)
        if d < dmin:
            dmin = d
        if d >= r_i or d == 0.0:
            continue
        _, s = inter_agent(d, r_c, r_d, r_i, h)
        s = max(s, -1e6)
        gx += s * dx / d
        gy += s * dy / d
    dx = x - target_xy[0]
    dy = y - target_xy[1]
    d = math.hypot(dx, dy)
    if d > 0.0:
        _, s = target(d, R_c, R_d)
        s = max(s, -1e6)
        gx += s * dx / d
        gy += s * dy / d
    return gx, gy, dmin
