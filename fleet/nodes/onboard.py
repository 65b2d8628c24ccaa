"""The robot's onboard loop, compiled: :mod:`fleet.nodes._onboard` (C, ``_onboard.c``).

One call runs a tick's onboard steps (guidance (4.3), outer loop (4.9), simulator (4.2), L1
inner loop (4.12)-(4.14), plant (4.1), odometry) with the same arithmetic, operation for
operation, as the Python functions of :meth:`fleet.nodes.robot.RobotNode._step` and
``_guide``: a run gives the same bits either way (``tests/test_onboard.py``). It covers the
built-in configuration (guidance law ``li2013``, inner loop ``l1``, ``pi``, ``proportional``
or ``ideal``, either estimator); any other (a plug-in's law or loop, piecewise L1, a loop
sampled at ``inner.period_s`` or sensed at ``inner.sense_period_s``) runs the Python loop.
So does every robot when the extension was not built (no C compiler at install) or when
``FLEET_ONBOARD=python`` asks for it (``FLEET_ONBOARD=c`` makes a missing extension an
error instead).
"""

from __future__ import annotations

import os
from array import array
from types import ModuleType
from typing import Any

from fleet.control.baselines import PI, PIState, Proportional
from fleet.control.l1 import L1Channel, L1State
from fleet.sim.estimation import Odo

ENV = "FLEET_ONBOARD"
CHOICES = ("auto", "c", "python")  # its values
# the state array's fields, as :meth:`fleet.nodes.robot.RobotNode._steps_compiled` packs them
STATE = (
    "t0", "tg_x", "tg_y", "tg_vx", "tg_vy", "tg_t", "tg_speed", "tg_heading",
    "sx", "sy", "sth", "v_s", "w_s", "v_c", "w_c", "u_v", "u_w",
    "x", "y", "theta", "v", "w", "ua_v", "ua_w",
    "lv_vhat", "lv_sigma", "lv_u", "lv_v", "lw_vhat", "lw_sigma", "lw_u", "lw_v",
    "e_t", "e_x", "e_y", "e_th", "e_ox", "e_oy", "e_oth", "e_cx", "e_cy", "e_cth", "e_cc", "e_cs",
    "p_xx", "p_xy", "p_xt", "p_yy", "p_yt", "p_tt",
)  # fmt: skip


def kernel() -> ModuleType | None:
    """The compiled module, or ``None`` when robots run the Python loop."""
    choice = os.environ.get(ENV, "auto")
    if choice not in CHOICES:
        raise ValueError(f"{ENV}={choice!r}: expected {', '.join(CHOICES)}")
    if choice == "python":
        return None
    try:
        from fleet.nodes import _onboard
    except ImportError:
        if choice == "c":
            raise ValueError(f"{ENV}=c but the compiled onboard loop is not built (reinstall with a C compiler)") from None
        return None
    if tuple(_onboard.STATE) != STATE or tuple(_onboard.ODO) != Odo._fields:
        raise AssertionError("the compiled onboard loop's layout differs from fleet/nodes/onboard.py: rebuild it")
    return _onboard


# the inner loops the kernel runs, by their class (the C code's INNER_* numbers)
INNER_KINDS: dict[type, int] = {type(None): 0, L1Channel: 1, Proportional: 2, PI: 3}


INNER_SLOTS = ("p00", "p01", "p10", "p11", "g00", "g01", "g10", "g11", "decay", "bound")  # named as L1's
CHANNEL_SLOTS = ("a", "b", "limit", "gain", "offset", "freq", "phase", "lag", "change_at", "factor", "alpha", "rest", "ah")


def _inner(prefix: str, c: Any) -> dict[str, float]:
    """A channel controller's parameters in the kernel's 10 slots (a baseline fills the first)."""
    if isinstance(c, L1Channel):
        p = [*c.phi, *c.gam, c.c_decay, c.params.sigma_bound]
    else:
        p = [c.k] if isinstance(c, Proportional) else [c.k_p, c.k_i, c.h] if isinstance(c, PI) else []
    return {f"{prefix}_{n}": v for n, v in zip(INNER_SLOTS, p + [0.0] * (len(INNER_SLOTS) - len(p)))}


def pack_inner(state: Any) -> tuple[float, float, float, float]:
    """A channel controller's state in the kernel's 4 slots (L1State, PIState, () or None)."""
    vals = tuple(state or ())
    return vals + (0.0,) * (4 - len(vals))  # type: ignore[return-value]


def unpack_inner(state: Any, vals: list[float]) -> Any:
    """The state of the same type as ``state`` from the kernel's 4 slots."""
    if isinstance(state, L1State):
        return L1State(*vals)
    if isinstance(state, PIState):
        return PIState(vals[0])
    return state


def _channel(prefix: str, c: Any) -> dict[str, float]:
    """A plant channel (4.1) in the kernel's 13 slots."""
    d = c.disturbance
    vals = (c.a, c.b, c.limit, d.state_gain, d.offset, d.freq_rps, d.phase_rad, c.lag_s, c.gain_change_at_s, c.gain_factor)
    return {f"{prefix}_{n}": v for n, v in zip(CHANNEL_SLOTS, (*vals, *c._decay))}


def params(s: Any, plant: Any, ctrl_v: Any, ctrl_w: Any, est_p: Any) -> tuple[ModuleType, array] | None:
    """The kernel and its parameter array for one robot, or ``None`` if its configuration is
    not the kernel's (or the kernel is not in use)."""
    k = kernel()
    if k is None or s.flocking.law != "li2013":
        return None
    kinds = {type(ctrl_v), type(ctrl_w)}
    if len(kinds) != 1 or (kind := INNER_KINDS.get(type(ctrl_v))) is None:
        return None
    f, o, e = s.flocking, s.outer, est_p
    named = {
        "cascade": float(f.cascade), "inner_kind": float(kind), "kalman": float(e.kalman), "h": s.h,
        "substeps": float(s.run.substeps), "guidance_every": float(s.run.guidance_every),
        "k_v": f.k_v, "k_omega": f.k_omega, "k_1": f.k_1, "k_2": f.k_2, "r_c": f.r_c_m, "r_d": f.r_d_m,
        "r_i": f.r_i_m, "pot_h": f.h, "R_c": f.R_c_m, "R_d": f.R_d_m, "speed_min": f.speed_min_mps,
        "speed_max": f.speed_max_mps, "turn_max": f.turn_rate_max_rps, "stop_margin": f.stop_margin_m,
        "k_x": o.k_x, "k_y": o.k_y, "k_theta": o.k_theta,
        **_inner("lv", ctrl_v), **_inner("lw", ctrl_w), **_channel("cv", plant.v), **_channel("cw", plant.w),
        "odo_speed_scale": e.odo_speed_scale, "odo_turn_scale": e.odo_turn_scale, "odo_turn_bias": e.odo_turn_bias_rps,
        "q_dist": e.q_dist, "q_turn": e.q_turn, "q_drift": e.q_drift, "q_walk_pos": e.q_walk_pos, "q_walk_th": e.q_walk_th,
    }  # fmt: skip
    if set(named) != set(k.PARAMS):
        raise AssertionError(
            f"the compiled onboard loop's parameters differ from fleet/nodes/onboard.py: {set(named) ^ set(k.PARAMS)}"
        )
    return k, array("d", [named[n] for n in k.PARAMS])
