"""Messages of the Chapter 2 UAVs (vision-based orbiting, :mod:`fleet.nodes.uav`).

A UAV of a cooperative run broadcasts, once per radio period, what the phase coupling of
(2.32) needs of it: the phase ``theta`` of its line of sight (from north, clockwise, at
``t_s``) and the rate at which its software believes it turns (``V_g cos eta / rho``,
(2.31c)), so that a receiver can carry a late phase forward to its own time. The broadcast
is spatial (:data:`fleet.wire.keys.SPATIAL`): its key ends in the sender's cell, placed at
its true position ``emu_x, emu_y`` (the radio's range gate uses it; the UAVs' software
never reads it). Telemetry reports, once per tick, what the UAV's software knows and
commands: the law's input, the target as it sees it, the estimator's state (2.8)-(2.12).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from fleet.wire import keys
from fleet.wire.messages import register


@register
@dataclass(frozen=True)
class UAVState:
    """A UAV's radio broadcast: its LOS phase (2.31c) and phase rate at ``t_s``."""

    TYPE: ClassVar[int] = 40
    TOPIC: ClassVar[str] = keys.UAV_STATE
    PLACE: ClassVar[tuple[str, str]] = ("emu_x", "emu_y")
    LOSSY: ClassVar[bool] = True
    robot_id: int
    tick: int
    t_s: float
    theta: float  # LOS heading from north, clockwise (rad)
    theta_rate: float  # its rate (rad/s)
    emu_x: float  # emulation only: the sender's true position
    emu_y: float


@register
@dataclass(frozen=True)
class UAVTelemetry:
    """Once per tick: the command, the law's input, the target as the software sees it."""

    TYPE: ClassVar[int] = 41
    TOPIC: ClassVar[str] = keys.UAV_TELEMETRY
    GROUND: ClassVar[bool] = True
    robot_id: int
    tick: int
    t_s: float
    turn_rate: float  # commanded psi' (rad/s, clockwise positive)
    speed: float  # ground speed V_g (m/s)
    eta: float  # the angle the law drives to 0: eta (2.16), (2.32) or eta_r (2.25), (2.29)
    range_est: float  # rho as the software sees it (m)
    theta_est: float  # LOS phase as the software sees it (rad)
    target_x: float  # the target's position as the software sees it now
    target_y: float
    est_t_s: float  # capture time of the newest camera frame the estimator took (-1: none yet)
    omega_hat_x: float  # adaptive estimate omega_hat (2.10), east and north (m/s)
    omega_hat_y: float
    omega_e_x: float  # filtered estimate omega_e (2.11) at est_t_s
    omega_e_y: float
    x_tilde: float  # |x_hat - x| of the predictor (2.9) (m)
    phase_error: float  # sum over the heard neighbours of (theta_i - theta_j - theta_dij) (2.32)
    neighbours: int
    fix_age_s: float  # age of the newest camera fix used (-1 before the first)
    frames_lost: int  # frames without the target (out of the image, or no ground under the ray)
