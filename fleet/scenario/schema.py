"""The core tables of a scenario, one frozen dataclass each, with their defaults and units
(the ``[run]``, ``[arena]``, ``[target]``, ``[flocking]``, ``[inner]``, ``[plant]``,
``[radio]``, ``[estimator]`` and ``[design]`` tables of a scenario file)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from fleet.control.l1 import L1Params
from fleet.control.simulator import FlockingParams


@dataclass(frozen=True)
class RunSpec:
    name: str = ""
    description: str = ""
    robots: int = 10
    duration_s: float = 60.0
    seed: int = 0
    tick_s: float = 0.05  # one control/message period
    substeps: int = 10  # onboard loops run at tick_s / substeps
    guidance_every: int = 1  # the flocking law (4.3) runs every this many onboard steps
    transient_s: float = 5.0  # metrics of tracking error start after this
    vehicle: str = "robot"  # the vehicles' node kind: robot (Chapter 4 unicycles) or a plug-in's
    # lockstep, processes: a node that sends no Done this long (wall clock) after a tick went
    # out is dropped from the barrier as hung, and taken back when it reports again
    hang_timeout_s: float = 10.0


@dataclass(frozen=True)
class ArenaSpec:
    init_x_m: tuple[float, float] = (-10.0, 10.0)
    init_y_m: tuple[float, float] = (-10.0, 10.0)
    init_min_separation_m: float = 3.0
    init_min_target_distance_m: float = 3.0
    body_radius_m: float = 0.25


@dataclass(frozen=True)
class TargetSpec:
    start_xy_m: tuple[float, float] = (0.0, 0.0)
    speed_mps: float = 1.0
    heading_rad: float = 0.0
    # (t_s, heading_rad) pairs: the heading switches to heading_rad at t_s
    heading_schedule: tuple[tuple[float, float], ...] = ()
    # if given, the target drives these points in order at speed_mps, then stops
    waypoints_m: tuple[tuple[float, float], ...] = ()
    body_radius_m: float = 0.25
    # white-noise acceleration of this power spectral density (m^2/s^3) on a straight path:
    # the constant-velocity target with process noise of (3.2); 0: exactly the path
    process_noise_psd_m2ps3: float = 0.0
    # a weaving path (Fig 2.6): speed speed_mps + speed_wave_mps sin(wave_radps t) and turn
    # rate turn_wave_radps sin(wave_radps t) (counter-clockwise positive, as heading_rad);
    # 0 amplitudes: the straight path
    speed_wave_mps: float = 0.0
    turn_wave_radps: float = 0.0
    wave_radps: float = 0.0


@dataclass(frozen=True)
class FlockingSpec:
    k_v: float = 2.0
    k_omega: float = 1.0
    k_1: float = 1.0
    k_2: float = 1.0
    r_c_m: float = 2.0
    r_d_m: float = 4.0
    r_i_m: float = 6.0
    h: float = 1.0
    R_c_m: float = 2.0
    R_d_m: float = 6.0
    speed_min_mps: float = 0.2
    speed_max_mps: float = 2.0
    turn_rate_max_rps: float = 1.0
    stop_margin_m: float = 0.25  # safety stop within r_c + margin of a neighbour ahead
    # false: robots exchange their measured states and the guidance law drives them directly
    cascade: bool = True
    law: str = "li2013"  # the simulator's guidance law (fleet.control.guidance; a plug-in may add one)

    def params(self) -> FlockingParams:
        d = dataclasses.asdict(self)
        d.pop("cascade")
        d.pop("law")
        return FlockingParams(**d)


@dataclass(frozen=True)
class PISpec:
    wn_rps: float = 2.0
    zeta: float = 0.9


@dataclass(frozen=True)
class ProportionalSpec:
    k_v: float = 2.0
    k_w: float = 2.0


@dataclass(frozen=True)
class InnerSpec:
    kind: str = "l1"  # a kind of fleet.control.inner: l1 | l1-piecewise | pi | proportional | ideal
    period_s: float = 0.0  # T_s, the inner loop's control period (0: every onboard step h)
    sense_period_s: float = 0.0  # the velocity sensor's period (0: every onboard step h)
    l1_v: L1Params = L1Params(2.0, 30.0, 1000.0, 50.0)
    l1_w: L1Params = L1Params(2.0, 25.0, 1000.0, 50.0)
    proportional: ProportionalSpec = ProportionalSpec()
    pi_v: PISpec = PISpec()
    pi_w: PISpec = PISpec()


@dataclass(frozen=True)
class DisturbanceSpec:
    state_gain: float = 0.0
    offset: float = 0.0
    freq_rps: float = 0.0
    phase_rad: float = 0.0
    # heterogeneity: each robot draws gain, offset x U[1-s, 1+s] and phase + U[-p, p]
    amplitude_spread: float = 0.0
    phase_spread_rad: float = 0.0


@dataclass(frozen=True)
class ChannelSpec:
    a: float = 0.2  # pole of G(s) = b/(s+a), 1/s
    b: float = 0.2
    limit: float = 3.0  # |v| <= limit (m/s) or |w| <= limit (rad/s)
    # heterogeneity: each robot draws a x U[1-s, 1+s] and b x U[1-s, 1+s]
    a_spread: float = 0.0
    b_spread: float = 0.0
    disturbance: DisturbanceSpec = DisturbanceSpec()
    # beyond (4.1), to stress the inner loops: an actuator lag 1/(lag_s s + 1) before the
    # channel, and the gain b times gain_factor from gain_change_at_s on (< 0: never)
    lag_s: float = 0.0
    gain_change_at_s: float = -1.0
    gain_factor: float = 1.0


@dataclass(frozen=True)
class PlantSpec:
    v: ChannelSpec = ChannelSpec()
    w: ChannelSpec = ChannelSpec()


@dataclass(frozen=True)
class LinkSpec:
    """Per-link override of the radio: messages from ``src`` to ``dst`` (-1: any)."""

    src: int = -1
    dst: int = -1
    loss: float = 0.0
    latency_ms: float = 0.0


@dataclass(frozen=True)
class RadioSpec:
    range_m: float = 8.0
    period_s: float = 0.1
    loss: float = 0.0  # long-run loss probability
    burst_len: float = 1.0  # mean burst length (1: Bernoulli, > 1: Gilbert-Elliott)
    latency_ms: float = 0.0
    jitter_ms: float = 0.0
    neighbour_timeout_s: float = 0.5
    links: tuple[LinkSpec, ...] = ()
    cell_m: float = 8.0  # spatial cells a robot listens to (fleet.sim.cells); 0: hear the whole fleet
    cell_margin_m: float = 1.0  # listening area: range_m + this around an anchor (hysteresis)


@dataclass(frozen=True)
class FaultSpec:
    """A scheduled fault, one ``[[faults]]`` table (:mod:`fleet.scenario.faults`): ``kind``
    one of kill, restart, freeze, partition, link, camera-off, positioning-off."""

    kind: str = ""
    start_s: float = 0.0
    end_s: float = -1.0  # < 0: an instant (kill, restart), or until the run's end
    robot: int = -1  # kill, restart, freeze
    camera: int = -1  # camera-off (-1: every camera)
    link: tuple[int, ...] = ()  # link: the two robots
    groups: tuple[str, ...] = ()  # partition: robot id lists, e.g. ["0-9", "10-29"]


@dataclass(frozen=True)
class EstimatorSpec:
    pos_gain: float = 0.3  # fraction of a fix's innovation applied
    heading_gain: float = 0.3
    compensate_latency: bool = True


@dataclass(frozen=True)
class DesignSpec:
    d_e_m: float = 0.5  # declared bound on robot-to-simulator distance
    lipschitz_v: float = 1.0  # L of z_v in v, condition (4.16)
    lipschitz_w: float = 0.0
