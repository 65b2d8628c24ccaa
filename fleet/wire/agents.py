"""Messages of the Chapter 3 agents (double integrators, :mod:`fleet.nodes.agent`).

An agent broadcasts, once per radio period, what (3.3) and (3.6) need of it: its virtual
ideal agent's state (3.8) and its prior estimate of the target with that estimate's
covariance (upper triangle of the 4 x 4 matrix over ``[x, y, vx, vy]``) and the agent's
number of neighbours (for the Metropolis consensus weights). The broadcast is spatial
(:data:`fleet.wire.keys.SPATIAL`): its key ends in the sender's cell, placed at the
sender's true position ``emu_x, emu_y`` (the radio's range gate uses it; the agents'
software never reads it). Telemetry reports, once per tick, what the agent's software
knows and commands.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from fleet.wire import keys
from fleet.wire.messages import register

COV_FIELDS = ("p00", "p01", "p02", "p03", "p11", "p12", "p13", "p22", "p23", "p33")


@register
@dataclass(frozen=True)
class AgentState:
    """An agent's radio broadcast: virtual agent (3.8), target estimate prior (3.3)."""

    TYPE: ClassVar[int] = 30
    TOPIC: ClassVar[str] = keys.AGENT_STATE
    PLACE: ClassVar[tuple[str, str]] = ("emu_x", "emu_y")
    LOSSY: ClassVar[bool] = True
    robot_id: int
    tick: int
    t_s: float
    x: float  # virtual ideal agent (or, without the cascade, the agent itself)
    y: float
    vx: float
    vy: float
    est_x: float  # prior estimate of the target at t_s
    est_y: float
    est_vx: float
    est_vy: float
    p00: float  # its covariance, upper triangle, row by row
    p01: float
    p02: float
    p03: float
    p11: float
    p12: float
    p13: float
    p22: float
    p23: float
    p33: float
    degree: int  # neighbours whose estimates the sender used
    emu_x: float  # emulation only: the sender's true position
    emu_y: float


@register
@dataclass(frozen=True)
class AgentTelemetry:
    """Once per tick: the virtual agent, the control and L1 estimates, the target estimate."""

    TYPE: ClassVar[int] = 31
    TOPIC: ClassVar[str] = keys.AGENT_TELEMETRY
    GROUND: ClassVar[bool] = True
    robot_id: int
    tick: int
    t_s: float
    x_id: float  # virtual ideal agent (3.8)
    y_id: float
    vx_id: float
    vy_id: float
    u_x: float  # control input (3.12)
    u_y: float
    sigma_x: float  # the L1 estimate sigma_hat (0 for other controllers)
    sigma_y: float
    est_x: float  # posterior estimate of the target (3.3)
    est_y: float
    est_vx: float
    est_vy: float
    est_pxx: float  # its position covariance
    est_pxy: float
    est_pyy: float
    neighbours: int
    measuring: bool
