"""One small UAV of Chapter 2 as a transport-agnostic node (a plug-in kind).

``UAVNode.tick(k, inbox)`` takes the messages delivered for tick ``k`` and returns what it
sends. Inside, two layers, as in the other vehicle kinds:

* **emulated hardware**: level flight at constant altitude, the kinematics (2.1) with the
  turn rate (and, for (2.29), the acceleration) held over the tick and the speed kept in
  the airframe's envelope; a gimbaled pinhole camera that, every ``frame_period_s``, takes
  the true target's image centroid (2.3) with pixel noise, from the attitude of a
  coordinated turn and the gimbal angles the software commanded, and hands it back
  ``camera_latency_s`` later with the GPS, attitude and gimbal of the capture (what the
  ground's image processing returns); the radio's receiving side
  (:class:`fleet.sim.receiver.Receiver`) for the cooperative case;
* **onboard software**: the target's position from each centroid (2.4), the fast
  estimator (2.8)-(2.12) run on the capture times (so latency delays its estimate but does
  not bias it), the target carried forward to now with the estimated velocity, the gimbal
  pointed at it, and the guidance law: (2.16) static target, (2.25) constant velocity,
  (2.29) time-varying (with V_g' as a second input), or (2.32) phase keeping over a string
  topology with the neighbours' phases heard on the radio (carried forward at their
  reported rate). ``feedback = "truth"`` feeds the law the target's true state (the
  thesis's comparison and its assumption for (2.29) and (2.32)); the camera and the
  estimator still run (unless ``camera_on = false``), so the estimate can be checked
  against Theorem 1 either way.

Truth leaves the node on the ``truth`` topic as ``(x, y, heading, speed, turn rate)`` in the
meaning every vehicle's truth has (heading from east, counter-clockwise; the thesis's psi is
from north, clockwise: ``heading = pi/2 - psi``). The guidance and plant step once per tick
(``run.substeps`` is not used: the arcs of (2.1) are exact for held inputs). The runtime
knows nothing of this kind: it registers its node kind, scenario table ``[uavs]``,
messages (:mod:`fleet.wire.uavs`), and (in :mod:`fleet.analysis.uavs`) its record columns
and metrics; its views are in :mod:`fleet.recording.uavs`.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

from fleet.analysis import uavs as ua  # its record observer and metrics register on import
from fleet.control import uav_estimator as E
from fleet.control import uav_guidance as G
from fleet.control.unicycle import wrap
from fleet.nodes import MAX_INDEX, register_vehicle
from fleet.scenario import Scenario, ScenarioError, register_section
from fleet.sim import streams
from fleet.sim import uav as U
from fleet.sim.receiver import Receiver
from fleet.wire import keys
from fleet.wire import messages as m
from fleet.wire.uavs import UAVState, UAVTelemetry

KIND = "uav"
NODE_ID0 = 2 + 2 * MAX_INDEX  # after the robots' and the agents' node ids
ORDER = 2
STATS_EVERY_S = 1.0
LAWS = ("static", "constant-velocity", "time-varying", "cooperative")
FEEDBACKS = ("estimate", "truth")
MAX_PHASE_RATE_RADPS = 100.0  # a heard phase rate beyond this is no UAV's: ignored


@dataclass(frozen=True)
class UAVsSpec:
    """The ``[uavs]`` table: Chapter 2's UAVs, their guidance law, camera and estimator.

    ``speeds_mps``, ``desired_ranges_m`` and ``altitudes_m`` hold one value for every UAV or
    one per UAV. The target is the scenario's ``[target]`` (its start, speed and path).
    """

    law: str = "static"  # static (2.16) | constant-velocity (2.25) | time-varying (2.29) | cooperative (2.32)
    feedback: str = "estimate"  # estimate: camera (2.3)-(2.4) + estimator (2.8)-(2.12) | truth: the target's state
    speeds_mps: tuple[float, ...] = (G.SPEED_MPS,)  # V_g (the start speed for (2.29))
    desired_ranges_m: tuple[float, ...] = (G.DESIRED_RANGE_M,)  # rho_d
    altitudes_m: tuple[float, ...] = (U.ALTITUDE_M,)  # h, above the target
    phases_deg: tuple[float, ...] = ()  # cooperative: desired LOS phase of each UAV, theta_dij = phase_i - phase_j
    gain_per_s: float = G.GAIN_PER_S  # k of (2.16), (2.25), (2.29c); k1 of (2.32)
    coupling_radps: float = G.COOP_K2_RADPS  # k2 of (2.32)
    init_range_m: tuple[float, float] = (U.INITIAL_RANGE_M, U.INITIAL_RANGE_M)  # start range, uniform in this
    speed_min_mps: float = 15.0  # the airframe's speed envelope (what (2.29b) may ask for)
    speed_max_mps: float = 45.0
    turn_rate_limit_radps: float = 0.0  # |psi'| bound of the airframe (0: none, as in the thesis)
    frame_period_s: float = 0.1  # camera frames (and estimator steps)
    camera_latency_s: float = 0.0  # capture to centroid back on board
    camera: U.CameraParams = U.CameraParams()
    estimator: E.EstimatorParams = E.EstimatorParams()
    extrapolate_phases: bool = True  # carry a neighbour's phase forward at its reported rate
    camera_on: bool = True  # false (feedback = "truth" only): no frames, no estimator (the UAVs are told the target)


def _validate(u: UAVsSpec) -> None:
    def need(ok: bool, msg: str) -> None:
        if not ok:
            raise ScenarioError(f"uavs.{msg}")

    need(u.law in LAWS, f"law must be one of {', '.join(LAWS)}; got '{u.law}'")
    need(u.feedback in FEEDBACKS, f"feedback must be one of {', '.join(FEEDBACKS)}; got '{u.feedback}'")
    for name in ("speeds_mps", "desired_ranges_m", "altitudes_m"):
        vals = getattr(u, name)
        need(len(vals) >= 1 and all(v > 0 for v in vals), f"{name} must hold values > 0")
    need(u.gain_per_s > 0 and u.coupling_radps >= 0, "need gain_per_s > 0 and coupling_radps >= 0")
    need(0 < u.init_range_m[0] <= u.init_range_m[1], "init_range_m must be [low, high] with 0 < low <= high")
    need(0 < u.speed_min_mps < u.speed_max_mps, "need 0 < speed_min_mps < speed_max_mps")
    need(u.turn_rate_limit_radps >= 0, "turn_rate_limit_radps must be >= 0 (0: none)")
    need(u.frame_period_s > 0 and u.camera_latency_s >= 0, "need frame_period_s > 0 and camera_latency_s >= 0")
    need(u.camera_on or u.feedback == "truth", "camera_on = false needs feedback = 'truth' (the law would see nothing)")
    c = u.camera
    need(c.focal_length_px > 0 and c.width_px > 0 and c.height_px > 0 and c.noise_std_px >= 0, "camera: bad intrinsics")
    e = u.estimator
    need(e.a_m_per_s < 0, f"estimator.a_m_per_s must be < 0 (A_m Hurwitz, (2.8)); got {e.a_m_per_s:g}")
    need(e.gain > 0 and e.filter_bandwidth_radps > 0 and e.q > 0, "estimator: gain, filter_bandwidth_radps and q must be > 0")
    need(e.velocity_bound_mps > 0, "estimator.velocity_bound_mps must be > 0")


def _ticks(s: Scenario, seconds: float, name: str) -> int:
    n = seconds / s.run.tick_s
    if abs(n - round(n)) > 1e-9:
        raise ScenarioError(f"uavs.{name} must be a whole number of ticks ({s.run.tick_s:g} s), got {seconds:g}")
    return int(round(n))


def _check(s: Scenario) -> None:
    if s.run.vehicle != KIND:
        return
    u, n, tg = s.uavs, s.run.robots, s.target
    for name in ("speeds_mps", "desired_ranges_m", "altitudes_m"):
        if len(getattr(u, name)) not in (1, n):
            raise ScenarioError(f"uavs.{name}: one value or one per UAV ({n}), got {len(getattr(u, name))}")
    speeds = [ua.value_of(u.speeds_mps, i) for i in range(n)]
    if not all(u.speed_min_mps <= v <= u.speed_max_mps for v in speeds):
        raise ScenarioError("uavs.speeds_mps must lie in [speed_min_mps, speed_max_mps]")
    if u.frame_period_s < s.run.tick_s:
        raise ScenarioError("uavs.frame_period_s must be at least run.tick_s")
    _ticks(s, u.frame_period_s, "frame_period_s")
    _ticks(s, u.camera_latency_s, "camera_latency_s")
    top = tg.speed_mps + abs(tg.speed_wave_mps)
    if u.estimator.velocity_bound_mps < top:
        raise ScenarioError(
            f"uavs.estimator.velocity_bound_mps {u.estimator.velocity_bound_mps:g} < the target's top speed {top:g}: "
            "Theorem 1 needs the projection set to hold the target's velocity"
        )
    if u.law in ("constant-velocity", "time-varying") and not u.estimator.velocity_bound_mps < min(speeds):
        raise ScenarioError(
            f"(2.24) needs V_g > V_t so that m > 0: uavs.estimator.velocity_bound_mps "
            f"{u.estimator.velocity_bound_mps:g} must be < every V_g (min {min(speeds):g})"
        )
    if u.law == "cooperative":
        if tg.speed_mps != 0 or tg.waypoints_m:
            raise ScenarioError("uavs.law 'cooperative' (2.32) is for a static target (Section 2.5): target.speed_mps must be 0")
        if len(u.phases_deg) != n:
            raise ScenarioError(f"uavs.phases_deg: one desired phase per UAV ({n}), got {len(u.phases_deg)}")
        ranges = tuple(ua.value_of(u.desired_ranges_m, i) for i in range(n))
        if not G.assumption1_holds(tuple(speeds), ranges):
            rates = ", ".join(f"{v / r:.4g}" for v, r in zip(speeds, ranges))
            raise ScenarioError(f"Assumption 1 needs one orbit rate V_i / rho_di for every UAV, got {rates} rad/s")


register_section(KIND + "s", UAVsSpec, _validate, _check)


# ----------------------------------------------------------------------------- start


def start_poses(s: Scenario, seed: int) -> list[tuple[float, float, float]]:
    """Each UAV's start ``(x, y, heading from east)``: at a range uniform in ``init_range_m``
    from the target's start, on a uniform bearing, with a uniform heading."""
    rng = streams.uav_start(seed)
    tx, ty = s.target.start_xy_m
    out = []
    for _ in range(s.run.robots):
        r, bearing, psi = rng.uniform(*s.uavs.init_range_m), rng.uniform(-math.pi, math.pi), rng.uniform(-math.pi, math.pi)
        out.append((tx + float(r * math.sin(bearing)), ty + float(r * math.cos(bearing)), wrap(0.5 * math.pi - float(psi))))
    return out


def facts(s: Scenario, seed: int, i: int) -> dict[str, object]:
    u = s.uavs
    return {
        "speed_mps": [ua.value_of(u.speeds_mps, i)],
        "desired_range_m": [ua.value_of(u.desired_ranges_m, i)],
        "altitude_m": [ua.value_of(u.altitudes_m, i)],
    }


# ----------------------------------------------------------------------------- the node


@dataclass(frozen=True)
class _Frame:
    """A camera frame on its way back: centroid and what the UAV knew when it was taken."""

    due: int
    t_c: float
    u_px: float
    v_px: float
    x_m: float
    y_m: float
    velocity: tuple[float, float]
    att: U.Attitude
    gimbal: U.Gimbal


@dataclass(frozen=True)
class _Picture:
    """The target as the software sees it at ``t``: position, velocity, speed rate, turn rate
    (from north, clockwise)."""

    x: float
    y: float
    vx: float
    vy: float
    accel: float
    turn: float


class UAVNode:
    kind = KIND

    def __init__(self, s: Scenario, index: int, seed: int = 0):
        self.s, self.id, self.seed = s, index, seed
        self.name = f"{KIND}/{index}"
        u = self.u = s.uavs
        self.tick_s = s.run.tick_s
        x, y, heading = start_poses(s, seed)[index]
        self.state = U.UAVState(x, y, wrap(0.5 * math.pi - heading))
        self.speed = ua.value_of(u.speeds_mps, index)
        self.rho_d = ua.value_of(u.desired_ranges_m, index)
        self.alt = ua.value_of(u.altitudes_m, index)
        self.plant = U.UAVParams(self.alt, u.turn_rate_limit_radps or math.inf)
        self.gp = G.GuidanceParams(u.gain_per_s, self.rho_d)
        self.cp = G.CooperativeParams(u.gain_per_s, u.coupling_radps)
        self.turn, self.accel = 0.0, 0.0
        self.eta, self.phase_error = math.nan, 0.0
        # hardware: the camera and the target it looks at
        self.cam_rng = streams.uav_camera(seed, index)
        self.frame_every = _ticks(s, u.frame_period_s, "frame_period_s")
        self.delay = _ticks(s, u.camera_latency_s, "camera_latency_s")
        self.frames: deque[_Frame] = deque()
        self.frames_lost = 0
        self.truth: m.TargetState | None = None
        self.truth_log: deque[m.TargetState] = deque(maxlen=3)  # the last three, one tick apart
        # software: the fixes, the estimator, the gimbal's aim
        self.est: E.EstimatorState | None = None
        self.est_t = -1.0
        self.fix: tuple[float, float, float] | None = None  # (t_c, x, y) of the newest target fix
        self.aim: tuple[float, float] | None = None
        # cooperative: the string topology's neighbours on the radio
        self.coop = u.law == "cooperative"
        self.radio = Receiver(s.radio, self.tick_s, index, seed, x, y)
        self.radio_every = max(1, int(round(s.radio.period_s / self.tick_s)))
        self.stats_every = max(1, int(round(STATS_EVERY_S / self.tick_s)))
        self.heard: dict[int, tuple[float, float, float]] = {}  # j -> (t, theta, rate)
        n = s.run.robots
        self.string = G.string_neighbours(n)[index]
        self.offsets = G.desired_offsets(tuple(math.radians(p) for p in u.phases_deg)) if self.coop else ()
        self.subscriptions = (keys.TARGET, keys.IMPAIR) + ((keys.UAV_STATES,) if self.coop else ())

    def area_for(self, published_tick: int):  # noqa: ANN201 - see fleet.sim.receiver
        return self.radio.area_for(published_tick)

    # ------------------------------------------------------------------ hardware

    def _attitude(self) -> U.Attitude:
        """Level, coordinated turn at the commanded rate (the IMU's attitude)."""
        return U.Attitude(U.coordinated_roll_rad(self.speed, self.turn), 0.0, self.state.psi_rad)

    def _capture(self, k: int, t: float) -> None:
        """A frame of the true target (2.3), the gimbal where the software aimed it."""
        tg, aim = self.truth, self.aim
        if tg is None or aim is None:
            return
        st, att = self.state, self._attitude()
        pos = (st.x_m, st.y_m, self.alt)
        g = U.point_gimbal(pos, att, (aim[0], aim[1], 0.0))
        try:
            uv = U.project(pos, att, g, (tg.x, tg.y, 0.0), self.u.camera, self.cam_rng)
        except ValueError:  # behind the camera
            uv = None
        if uv is None or not U.in_view(*uv, self.u.camera):
            self.frames_lost += 1
            return
        self.frames.append(_Frame(k + self.delay, t, *uv, st.x_m, st.y_m, U.velocity(self.speed, st.psi_rad), att, g))

    # ------------------------------------------------------------------ software

    def _take(self, f: _Frame) -> None:
        """A centroid back on board: the target's position (2.4), one estimator step (2.8)-(2.11)."""
        try:
            xt, yt = U.locate_target(f.u_px, f.v_px, f.x_m, f.y_m, self.alt, f.att, f.gimbal, self.u.camera)
        except ValueError:
            self.frames_lost += 1
            return
        rel = (xt - f.x_m, yt - f.y_m)
        p = self.u.estimator
        if self.est is None:
            self.est = E.init(rel, f.velocity, p)
        else:
            self.est = E.step(self.est, rel, f.velocity, p, f.t_c - self.est_t)
        self.est_t = f.t_c
        self.fix = (f.t_c, xt, yt)

    def _estimated(self, t: float) -> _Picture | None:
        """The fix carried to ``t`` at the filtered velocity omega_e; its rates from
        omega_e' = c (omega_hat - omega_e) (2.11)."""
        if self.fix is None or self.est is None:
            return None
        t_c, x, y = self.fix
        (wx, wy), (hx, hy) = self.est.omega_e_mps, self.est.omega_hat_mps
        c = self.u.estimator.filter_bandwidth_radps
        dx, dy = c * (hx - wx), c * (hy - wy)
        v2 = wx * wx + wy * wy
        accel = (wx * dx + wy * dy) / math.sqrt(v2) if v2 > 1e-12 else 0.0
        turn = (dx * wy - wx * dy) / v2 if v2 > 1e-12 else 0.0  # d/dt atan2(wx, wy)
        return _Picture(x + wx * (t - t_c), y + wy * (t - t_c), wx, wy, accel, turn)

    def _true(self, t: float) -> _Picture | None:
        """The target's true state (of this tick), carried to ``t``; its speed rate over the
        coming tick from the last three states (a quadratic through them, extrapolated: the
        speed (2.29b) then gives the UAV keeps V_g / V_t to O(tick^3) per tick, where a
        backward difference, a tick late, lets it drift by ~4 % over 1000 s)."""
        tg = self.truth
        if tg is None:
            return None
        vx, vy = tg.v * math.cos(tg.theta), tg.v * math.sin(tg.theta)
        v = [x.v for x in self.truth_log]
        dt = self.tick_s
        if len(v) == 3:
            accel = (2.0 * v[2] - 3.0 * v[1] + v[0]) / dt
        elif len(v) == 2:
            accel = (v[1] - v[0]) / dt
        else:
            accel = 0.0
        dt = t - tg.t_s
        return _Picture(tg.x + vx * dt, tg.y + vy * dt, vx, vy, accel, -tg.w)  # w: counter-clockwise; psi_t': clockwise

    def _picture(self, t: float) -> _Picture | None:
        return self._true(t) if self.u.feedback == "truth" else self._estimated(t)

    def _phase_error(self, t: float, theta: float) -> float:
        """sum_{j in N_i heard} (theta_i - theta_j - theta_dij) of (2.32), each term wrapped."""
        e = 0.0
        for j in self.string:
            got = self.heard.get(j)
            if got is not None:
                t_j, th_j, rate_j = got
                th = th_j + rate_j * (t - t_j) if self.u.extrapolate_phases else th_j
                e += wrap(theta - th - self.offsets[self.id][j])
        return e

    def _guide(self, t: float, tg: _Picture) -> tuple[float, float]:
        """The law's turn rate and acceleration (the speed changes only under (2.29))."""
        st, v, law = self.state, self.speed, self.u.law
        if law in ("static", "cooperative"):
            rel = U.relative_state(st, tg.x, tg.y)
            self.eta = rel.eta_rad
            if law == "static":
                return G.static_target(rel.eta_rad, v, self.gp), 0.0  # (2.16)
            self.phase_error = self._phase_error(t, rel.theta_rad)
            return G.cooperative(rel.eta_rad, v, self.rho_d, self.phase_error, self.cp), 0.0  # (2.32)
        fs = U.target_frame_state(st, v, tg.x, tg.y, tg.vx, tg.vy)
        self.eta = fs.eta_r_rad
        if law == "constant-velocity":
            mm = G.turn_rate_ratio(v, st.psi_rad, tg.vx, tg.vy)  # (2.24)
            return G.constant_velocity_target(fs.eta_r_rad, fs.rel_speed_mps, mm, self.gp), 0.0  # (2.25)
        vt, psi_t = math.hypot(tg.vx, tg.vy), math.atan2(tg.vx, tg.vy)
        return G.time_varying_target(
            fs.eta_r_rad, fs.rel_speed_mps, fs.rel_heading_rad, v, st.psi_rad, vt, psi_t, tg.accel, tg.turn, self.gp
        )  # (2.29)

    # ------------------------------------------------------------------ tick

    def tick(self, k: int, inbox: list[m.Message]) -> list[m.Message]:
        t = k * self.tick_s
        st = self.state
        for msg in inbox:
            if isinstance(msg, m.TargetState):
                if self.truth_log and msg.tick != self.truth_log[-1].tick + 1:
                    self.truth_log.clear()  # not one tick apart: no rate from these
                self.truth = msg
                self.truth_log.append(msg)
            elif isinstance(msg, UAVState):
                self.radio.hear(k, msg, st.x_m, st.y_m)
            elif isinstance(msg, m.Impair):
                self.radio.impair(msg)
        for msg in self.radio.due(k):
            old = self.heard.get(msg.robot_id)
            if (old is None or msg.t_s > old[0]) and abs(msg.theta_rate) <= MAX_PHASE_RATE_RADPS and msg.t_s <= t:
                self.heard[msg.robot_id] = (msg.t_s, wrap(msg.theta), msg.theta_rate)
        for j in [j for j, h in self.heard.items() if t - h[0] > self.s.radio.neighbour_timeout_s]:
            del self.heard[j]
            self.radio.counts["forgotten"] += 1
        # the gimbal: at the target as the software last saw it (the operator's designation first)
        seen = self._estimated(t)
        if seen is not None:
            self.aim = (seen.x, seen.y)
        elif self.aim is None and self.truth is not None:
            self.aim = (self.truth.x, self.truth.y)
        if self.u.camera_on and k % self.frame_every == 0:
            self._capture(k, t)
        while self.frames and self.frames[0].due <= k:
            self._take(self.frames.popleft())
        tg = self._picture(t)
        if tg is None:  # nothing seen yet: hold the turn
            turn, accel = self.turn, 0.0
        else:
            turn, accel = self._guide(t, tg)
        u = self.u
        lim = u.turn_rate_limit_radps
        turn = turn if math.isfinite(turn) else 0.0
        self.turn = min(max(turn, -lim), lim) if lim > 0 else turn
        self.accel = accel if math.isfinite(accel) else 0.0
        v1 = min(max(self.speed + self.accel * self.tick_s, u.speed_min_mps), u.speed_max_mps)
        self.state = U.step(st, self.turn, 0.5 * (self.speed + v1), self.plant, self.tick_s)  # (2.1)
        self.speed = v1
        self.radio.follow(k, self.state.x_m, self.state.y_m)
        return self._publish(k + 1)

    def _publish(self, k1: int) -> list[m.Message]:
        t1 = k1 * self.tick_s
        st = self.state
        out: list[m.Message] = [
            m.Truth(self.id, k1, t1, st.x_m, st.y_m, wrap(0.5 * math.pi - st.psi_rad), self.speed, -self.turn)
        ]
        now = self._picture(t1)
        if now is not None:
            rel = U.relative_state(st, now.x, now.y)
            vt, psi_t = math.hypot(now.vx, now.vy), math.atan2(now.vx, now.vy)
            theta_rate = U.relative_rates(rel, st.psi_rad, self.turn, self.speed, vt, psi_t)[2]
            rng, theta, tx, ty = rel.range_m, rel.theta_rad, now.x, now.y
        else:
            rng = theta = tx = ty = theta_rate = math.nan
        if self.coop and k1 % self.radio_every == 0 and now is not None:
            out.append(UAVState(self.id, k1, t1, theta, theta_rate, st.x_m, st.y_m))
            self.radio.counts["sent"] += 1
        e = self.est
        if e is not None:
            omega_hat, omega_e = e.omega_hat_mps, e.omega_e_mps
            x_tilde = math.hypot(e.x_hat_m[0] - e.x_m[0], e.x_hat_m[1] - e.x_m[1])
        else:
            omega_hat = omega_e = (math.nan, math.nan)
            x_tilde = math.nan
        fix_age = t1 - self.fix[0] if self.fix is not None else -1.0
        nan0 = lambda x: 0.0 if not math.isfinite(x) else x  # noqa: E731 - the wire carries finite numbers only
        out.append(
            UAVTelemetry(
                self.id,
                k1,
                t1,
                self.turn,
                self.speed,
                nan0(self.eta),
                nan0(rng),
                nan0(theta),
                nan0(tx),
                nan0(ty),
                self.est_t,
                nan0(omega_hat[0]),
                nan0(omega_hat[1]),
                nan0(omega_e[0]),
                nan0(omega_e[1]),
                nan0(x_tilde),
                self.phase_error,
                len(self.heard),
                fix_age,
                self.frames_lost,
            )
        )
        if k1 % self.stats_every == 0:
            out.append(self.radio.stats(k1))
        return out

    def finish(self) -> list[m.Message]:
        return [self.radio.stats(-1)]


register_vehicle(KIND, UAVNode, NODE_ID0, ORDER, start_poses, facts)
