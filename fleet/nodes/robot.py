"""One unicycle robot as a transport-agnostic node (Chapter 4).

``RobotNode.tick(k, inbox)`` takes the messages delivered for tick ``k`` and returns the
messages it sends. Inside, two layers:

* **emulated hardware**: the plant (4.1) with its own unknown channels and disturbances,
  and the radio's receiving side (range gate, loss, latency; :mod:`fleet.sim.radio`);
* **onboard software**, at ``substeps`` steps per tick: pose estimate from odometry and
  camera fixes, the simulator (4.2)-(4.3), Kanayama's outer loop (4.9) and the inner loop
  (L1 (4.12)-(4.14) or a baseline).

The software reads only the estimate, the target broadcast and the simulator states the
radio delivered; ground truth leaves the node only on the ``truth`` emulation topic.
"""

from __future__ import annotations

import math
from array import array
from dataclasses import dataclass
from typing import Any

import numpy as np

from fleet.control import guidance, inner, kanayama
from fleet.control.unicycle import arc, wrap
from fleet.nodes import Kind, Tool, onboard, register, vehicle_count
from fleet.scenario import ChannelSpec, Scenario, faults
from fleet.sim import cells, estimation, streams
from fleet.sim.plant import Channel, Disturbance, Plant, PlantState
from fleet.sim.receiver import Receiver
from fleet.wire import keys
from fleet.wire import messages as m
from fleet.wire.messages import PoseFix

STATS_EVERY_S = 1.0


_POSES: dict[tuple[Scenario, int], tuple[tuple[float, float, float], ...]] = {}
POSES_CACHE_MAX = 8


def initial_poses(s: Scenario, seed: int) -> list[tuple[float, float, float]]:
    """Random starting poses, ``init_min_separation_m`` apart and clear of the target.

    Uniform in the arena's start box, heading uniform in (-pi, pi], by rejection sampling
    (the same list in every process for a given scenario and seed). Kept per (scenario,
    seed): placing 100 robots takes ~25 ms, and every robot needs its own pose; the launcher
    places them once (its collector) and the nodes it forks inherit the list.
    """
    got = _POSES.get((s, seed))
    if got is None:
        if len(_POSES) >= POSES_CACHE_MAX:
            _POSES.clear()
        got = _POSES[(s, seed)] = tuple(_place(s, seed))
    return list(got)


def _place(s: Scenario, seed: int) -> list[tuple[float, float, float]]:
    rng = streams.initial_poses(seed)
    a = s.arena
    tx, ty = s.target.start_xy_m
    out: list[tuple[float, float, float]] = []
    tries = 0
    while len(out) < s.run.robots:
        tries += 1
        if tries > 200_000:
            raise ValueError(f"cannot place {s.run.robots} robots {a.init_min_separation_m} m apart in the start box")
        x = float(rng.uniform(*a.init_x_m))
        y = float(rng.uniform(*a.init_y_m))
        th = float(np.pi - rng.uniform(0.0, 2 * np.pi))
        if math.hypot(x - tx, y - ty) < a.init_min_target_distance_m:
            continue
        if all(math.hypot(x - px, y - py) >= a.init_min_separation_m for px, py, _ in out):
            out.append((x, y, th))
    return out


def _channel(spec: ChannelSpec, rng: np.random.Generator, h: float) -> Channel:
    """Draw one robot's channel from the scenario's heterogeneity box."""
    a = spec.a * (1.0 + rng.uniform(-spec.a_spread, spec.a_spread)) if spec.a_spread else spec.a
    b = spec.b * (1.0 + rng.uniform(-spec.b_spread, spec.b_spread)) if spec.b_spread else spec.b
    d = spec.disturbance
    amp = 1.0 + (rng.uniform(-d.amplitude_spread, d.amplitude_spread) if d.amplitude_spread else 0.0)
    ph = d.phase_rad + (rng.uniform(-d.phase_spread_rad, d.phase_spread_rad) if d.phase_spread_rad else 0.0)
    change = spec.gain_change_at_s if spec.gain_change_at_s >= 0 else math.inf
    return Channel(
        a, b, spec.limit, Disturbance(d.state_gain * amp, d.offset * amp, d.freq_rps, ph), h, spec.lag_s, change, spec.gain_factor
    )


def estimator_params(s: Scenario, robot_id: int, seed: int) -> estimation.EstimatorParams:
    """One robot's estimator: the scenario's tuning plus its own odometry errors."""
    e, f, o = s.estimator, s.positioning.filter, s.positioning.odometry
    u = streams.odometry(seed, robot_id).uniform(-1.0, 1.0, 3)
    return estimation.EstimatorParams(
        e.pos_gain,
        e.heading_gain,
        e.compensate_latency,
        history_s=f.history_s,
        kalman=f.kind == "kalman",
        gate_sigma=f.gate_sigma,
        reacquire_after=f.reacquire_after,
        q_dist=f.dist_noise_m_per_sqrt_m**2,
        q_turn=f.turn_noise_rad_per_sqrt_rad**2,
        q_drift=f.drift_rad_per_sqrt_m**2,
        q_walk_pos=f.walk_m_per_sqrt_s**2,
        q_walk_th=f.walk_rad_per_sqrt_s**2,
        r_floor_pos=f.fix_floor_m**2,
        r_floor_th=f.fix_floor_rad**2,
        p0_pos=f.initial_sigma_m**2,
        p0_th=f.initial_sigma_rad**2,
        odo_speed_scale=1.0 + o.speed_scale_spread * float(u[0]),
        odo_turn_scale=1.0 + o.turn_scale_spread * float(u[1]),
        odo_turn_bias_rps=o.turn_bias_rps * float(u[2]),
    )


def robot_plant(s: Scenario, robot_id: int, seed: int) -> Plant:
    rng = streams.plant(seed, robot_id)
    return Plant(_channel(s.plant.v, rng, s.h), _channel(s.plant.w, rng, s.h))


def plant_facts(s: Scenario, seed: int, robot_id: int) -> dict[str, Any]:
    """The robot's drawn plant channels (4.1), for the recording."""
    p = robot_plant(s, robot_id, seed)
    return {"plant_v_ab": [p.v.a, p.v.b], "plant_w_ab": [p.w.a, p.w.b]}


def inner_loops(s: Scenario, plant_nominal: tuple[ChannelSpec, ChannelSpec]) -> tuple[Any, Any]:
    """The inner-loop controller pair the scenario selects (:mod:`fleet.control.inner`)."""
    return inner.build(s, plant_nominal, s.h)


@dataclass
class _Neighbour:
    t: float
    x: float
    y: float
    theta: float
    v: float
    w: float


class RobotNode:
    """A Chapter-4 robot: emulated hardware plus onboard software."""

    kind = "robot"

    def __init__(
        self,
        s: Scenario,
        robot_id: int,
        seed: int,
        pose: tuple[float, float, float] | None = None,
        restart_tick: int | None = None,
    ):
        """``pose``: where it stands (default: its start); ``restart_tick``: a process started
        afresh at that tick (a restart, scheduled or live: it restarts there either way)."""
        self.s, self.id, self.seed = s, robot_id, seed
        self.name = f"robot/{robot_id}"
        x, y, th = pose if pose is not None else initial_poses(s, seed)[robot_id]
        self.h = s.h
        self.plant = robot_plant(s, robot_id, seed)
        self.truth = PlantState(x, y, th)
        self.ctrl_v, self.ctrl_w = inner_loops(s, (s.plant.v, s.plant.w))
        self.cs_v = self.ctrl_v.init() if self.ctrl_v else None
        self.cs_w = self.ctrl_w.init() if self.ctrl_w else None
        self.guide = guidance.make(s)  # the simulator's flocking law (4.3), or a plug-in's
        self.cascade = s.flocking.cascade
        self.est_p = estimator_params(s, robot_id, seed)
        # the robot is deployed at a surveyed pose: estimate and simulator start there (4.2)
        self.est = estimation.init(0.0, x, y, th, self.est_p)
        self.sim = (x, y, th)
        # the onboard loop compiled (fleet/nodes/_onboard.c), where the configuration is its own
        self.kernel = onboard.params(s, self.plant, self.ctrl_v, self.ctrl_w, self.est_p)
        if self.kernel is not None:
            self.odo_out = array("d", bytes(8 * len(estimation.Odo._fields) * s.run.substeps))
        self.v_s = self.w_s = self.v_c = self.w_c = self.u_v = self.u_w = 0.0
        self.n_neighbours = self.n_stale = 0
        self.stale_after_s = m.STALE_PERIODS * s.radio.period_s  # a neighbour's state this old is stale
        self.rx = Receiver(s.radio, s.run.tick_s, robot_id, seed, x, y)  # the emulated radio's receiving side
        self.radio_every = max(1, int(round(s.radio.period_s / s.run.tick_s)))
        self.stats_every = max(1, int(round(STATS_EVERY_S / s.run.tick_s)))
        self.neighbours: dict[int, _Neighbour] = {}
        self.target: m.TargetState | None = None
        self.faults = faults.schedule(s)
        if restart_tick is not None and not self.faults.restarts(robot_id, restart_tick):  # a live restart
            spec = f"restart:robot-{robot_id}@{restart_tick * s.run.tick_s:g}s"
            self.faults = self.faults.plus(faults.Fault("restart", restart_tick, restart_tick + 1, robot_id), spec)
        self.subscriptions = (
            keys.ROBOT_SIM,
            keys.TARGET,
            keys.POSE.format(robot_id=robot_id),
            keys.IMPAIR,
            keys.IMPAIR_LINK,
            keys.FAULT,
        )

    def area_for(self, published_tick: int) -> frozenset[cells.Cell] | None:
        """The cells whose simulator states published during that tick this robot hears
        (``None``: every cell, or a tick it no longer remembers)."""
        return self.rx.area_for(published_tick)

    def _deliver_due(self, k: int) -> None:
        for msg in self.rx.due(k):
            old = self.neighbours.get(msg.robot_id)
            if old is None or msg.t_s > old.t:
                self.neighbours[msg.robot_id] = _Neighbour(msg.t_s, msg.x, msg.y, msg.theta, msg.v, msg.w)

    # ------------------------------------------------------------------ tick

    def tick(self, k: int, inbox: list[m.Message]) -> list[m.Message]:
        s = self.s
        t0 = k * s.run.tick_s
        for msg in inbox:  # live faults (fleet fault) act from this tick, even on a dead robot
            if isinstance(msg, m.FaultCommand) and (live := faults.from_command(msg, k, s)) is not None:
                self.faults = self.faults.plus(*live)
        if self.faults.restarts(self.id, k):
            self._restart(k)
            inbox = []  # a fresh process: it has heard nothing yet
        down = self.faults.robot_down(self.id, k)
        if down is not None:  # killed or frozen: no tick runs, nothing is heard or sent
            if down == "killed":
                self.rx.pending.clear()
                self.neighbours.clear()
            self.rx.follow(k, self.truth.x, self.truth.y)  # where it stands: the area the host listens to
            return []
        for msg in inbox:
            if isinstance(msg, m.SimState):
                self.rx.hear(k, msg, self.truth.x, self.truth.y, self.faults.blocked)
            elif isinstance(msg, m.TargetState):
                self.target = msg
            elif isinstance(msg, PoseFix):
                if msg.robot_id == self.id:
                    self.est = estimation.apply_fix(self.est, msg, self.est_p)
            elif isinstance(msg, (m.Impair, m.LinkImpair)):
                self.rx.impair(msg)
        self._deliver_due(k)
        timeout = s.radio.neighbour_timeout_s
        for rid in [r for r, n in self.neighbours.items() if t0 - n.t > timeout]:
            del self.neighbours[rid]
            self.rx.counts["forgotten"] += 1
        # neighbours' simulators (and the target) are extrapolated at constant velocity from
        # their stamps; the flocking law runs every `guidance_every` onboard steps
        nb = [(n.x, n.y, n.v * math.cos(n.theta), n.v * math.sin(n.theta), n.t) for _, n in sorted(self.neighbours.items())]
        self.n_neighbours = len(nb)
        self.n_stale = sum(1 for n in self.neighbours.values() if t0 - n.t > self.stale_after_s)
        tgt = self.target
        if tgt is not None:
            tg = (tgt.x, tgt.y, tgt.v * math.cos(tgt.theta), tgt.v * math.sin(tgt.theta), tgt.t_s, tgt.v, tgt.theta)
        else:  # nothing heard yet: assume the declared start
            x0, y0 = s.target.start_xy_m
            tg = (x0, y0, 0.0, 0.0, 0.0, s.target.speed_mps, s.target.heading_rad)
        self._steps(t0, nb, tg)
        self.rx.follow(k, self.truth.x, self.truth.y)
        out: list[m.Message] = []
        k1 = k + 1
        t1 = k1 * s.run.tick_s
        tr = self.truth
        if k1 % self.radio_every == 0:
            sx, sy, sth = self.sim
            out.append(m.SimState(self.id, k1, t1, sx, sy, wrap(sth), self.v_s, self.w_s, tr.x, tr.y))
            self.rx.counts["sent"] += 1
        out.append(m.Truth(self.id, k1, t1, tr.x, tr.y, wrap(tr.theta), tr.v, tr.w))
        e = self.est
        sig_v, sig_w = inner.sigma_hat(self.cs_v), inner.sigma_hat(self.cs_w)
        age = t1 - e.last_fix_t if e.last_fix_t > -math.inf else -1.0
        out.append(
            m.Telemetry(
                self.id,
                k1,
                t1,
                self.sim[0],
                self.sim[1],
                wrap(self.sim[2]),
                self.v_s,
                self.w_s,
                e.x,
                e.y,
                wrap(e.th),
                self.v_c,
                self.w_c,
                self.u_v,
                self.u_w,
                sig_v,
                sig_w,
                self.n_neighbours,
                age,
                self.n_stale,
                self.rx.counts["forgotten"],
            )
        )
        if k1 % self.stats_every == 0:
            out.append(self.stats(k1))
        return out

    def stats(self, k: int) -> m.RadioStats:
        return self.rx.stats(k)

    def _guide(self, t: float, nb: list[tuple[float, ...]], tg: tuple[float, ...]) -> None:
        """Simulator inputs (v_s, w_s) from the flocking law (4.3) at time t."""
        neigh = [(x + vx * (t - ts), y + vy * (t - ts)) for x, y, vx, vy, ts in nb]
        txy = (tg[0] + tg[2] * (t - tg[4]), tg[1] + tg[3] * (t - tg[4]))
        x, y, th = self.sim if self.cascade else (self.est.x, self.est.y, self.est.th)
        self.v_s, self.w_s = self.guide(x, y, th, neigh, txy, tg[5], tg[6])

    def _step(self, t: float) -> None:
        """One onboard step of length h at time t: outer loop, inner loop, plant, odometry."""
        h, v_s, w_s, e = self.h, self.v_s, self.w_s, self.est
        if self.cascade:
            xs, ys, ths = self.sim
            xe, ye, the = kanayama.error(e.x, e.y, e.th, xs, ys, ths)  # (4.7)
            v_c, w_c = kanayama.command(xe, ye, the, v_s, w_s, self.s.outer)  # (4.9)
            self.sim = arc(xs, ys, ths, v_s, w_s, h)  # (4.2)
        else:  # no cascade: the guidance law drives the robot itself
            v_c, w_c = v_s, w_s
        self.v_c, self.w_c = v_c, w_c
        tr = self.truth
        if self.ctrl_v is None:
            self.truth = self.plant.track(tr, v_c, w_c)
            self.u_v, self.u_w = v_c, w_c
        else:
            self.u_v, self.cs_v = self.ctrl_v.step(self.cs_v, tr.v, v_c)  # (4.12)-(4.14)
            self.u_w, self.cs_w = self.ctrl_w.step(self.cs_w, tr.w, w_c)
            self.truth = self.plant.step(tr, self.u_v, self.u_w, t)  # (4.1)
        # odometry: the wheel speeds over the step, trapezoidal (the robot's own measurement)
        nt = self.truth
        self.est = estimation.propagate(e, 0.5 * (tr.v + nt.v), 0.5 * (tr.w + nt.w), h, self.est_p)
        if not self.cascade:
            self.sim = (self.est.x, self.est.y, self.est.th)

    def _steps(self, t0: float, nb: list[tuple[float, ...]], tg: tuple[float, ...]) -> None:
        """The tick's onboard steps from ``t0``: the flocking law every ``guidance_every``
        steps, then the outer and inner loops, the plant and the odometry (compiled where
        the configuration is the kernel's: the same bits, :mod:`fleet.nodes.onboard`).
        ``nb``: the neighbours' simulators ``(x, y, vx, vy, t)``; ``tg``: the target's
        ``(x, y, vx, vy, t, speed, heading)``."""
        if self.kernel is not None:
            self._steps_compiled(t0, nb, tg)
            return
        every = self.s.run.guidance_every
        for j in range(self.s.run.substeps):
            t = t0 + j * self.h
            if j % every == 0:
                self._guide(t, nb, tg)
            self._step(t)

    def _steps_compiled(self, t0: float, nb: list[tuple[float, ...]], tg: tuple[float, ...]) -> None:
        """:meth:`_steps` in one call of the compiled loop: the state packed into its array
        (``onboard.STATE``), run, and unpacked into the same objects the Python loop keeps."""
        e, cv, cw = self.est, onboard.pack_inner(self.cs_v), onboard.pack_inner(self.cs_w)
        st = array("d", (t0, *tg, *self.sim, self.v_s, self.w_s, self.v_c, self.w_c, self.u_v, self.u_w, *self.truth))
        st.extend((*cv, *cw, e.t, e.x, e.y, e.th, e.ox, e.oy, e.oth, e.cx, e.cy, e.cth, e.cc, e.cs, *e.p))
        neighbours = array("d", [v for n in nb for v in n])
        kernel, params = self.kernel  # type: ignore[misc]
        kernel.tick(params, st, neighbours, self.odo_out)
        v = st.tolist()
        self.sim = (v[8], v[9], v[10])
        self.v_s, self.w_s, self.v_c, self.w_c, self.u_v, self.u_w = v[11:17]
        self.truth = PlantState(*v[17:24])
        self.cs_v, self.cs_w = onboard.unpack_inner(self.cs_v, v[24:28]), onboard.unpack_inner(self.cs_w, v[28:32])
        fields = iter(self.odo_out.tolist())  # the tick's odometry records, field after field
        recs = list(map(estimation.Odo._make, zip(*[fields] * len(estimation.Odo._fields))))
        hist = estimation.extend_history(e.history, recs, self.est_p.history_s)
        self.est = estimation.EstState(*v[32:44], tuple(v[44:50]), hist, e.last_fix_t, e.rejected)

    def _restart(self, k: int) -> None:
        """A fresh process at tick ``k`` (``restart`` fault): estimate and simulator start at
        the robot's true pose (which a restarted process is told: wrapped, at rest), its radio
        from nothing (counters included, as in a new process); the schedule stays."""
        tr, kept = self.truth, self.faults
        pose = (tr.x, tr.y, wrap(tr.theta))
        self.__init__(self.s, self.id, self.seed, pose)  # type: ignore[misc]
        self.faults = kept
        self.rx = Receiver(self.s.radio, self.s.run.tick_s, self.id, self.seed, pose[0], pose[1], boot_tick=k)
        self.est = estimation.init(k * self.s.run.tick_s, *pose, self.est_p)

    def finish(self) -> list[m.Message]:
        return [self.stats(-1)]


def _fault_spec(text: str) -> Any:
    import argparse

    try:
        return faults.parse_live(text)
    except faults.FaultError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _fault_arguments(p: Any) -> None:
    p.add_argument("fault", type=_fault_spec, help="KIND[:WHAT] as for --fault, without its time (e.g. kill:robot-3)")
    p.add_argument("--for-s", type=float, default=-1.0, help="how long a windowed fault lasts (default: to the end)")


def _fault_message(args: Any) -> m.FaultCommand:
    return faults.command(args.fault, args.for_s)


def _fault_describe(args: Any) -> str:
    spec = faults.describe(args.fault).split("@")[0]
    return spec + (f" for {args.for_s:g} s" if args.for_s > 0 else "")


NODE_ID0 = 2  # robot i is node 2 + i (0 the target, 1 the positioning service)
ORDER = 2  # robots tick after the target and the positioning service

register(
    Kind(
        "robot",
        build=lambda s, seed, index, ctx: RobotNode(
            s, index, seed, ctx.config.get("pose") if ctx else None, ctx.config.get("restart_tick") if ctx else None
        ),
        count=vehicle_count("robot"),
        node_id0=NODE_ID0,
        order=ORDER,
        many=True,
        vehicle=True,
        start=initial_poses,
        facts=plant_facts,
        process_faults=True,
        tools=(
            Tool(
                "fault",
                "inject a fault into a running fleet, live: fleet fault kill:robot-3, fleet fault partition:0-9|10-29 --for-s 10",
                _fault_arguments,
                _fault_message,
                _fault_describe,
            ),
        ),
    )
)
