"""One double-integrator agent of Chapter 3 as a transport-agnostic node (a plug-in kind).

``AgentNode.tick(k, inbox)`` takes the messages delivered for tick ``k`` and returns what
it sends. Inside, two layers, as in the unicycle robot (:mod:`fleet.nodes.robot`):

* **emulated hardware**: the agent (3.1) with its unknown input gain omega, theta(t) and
  sigma(t); its sensor of the target's position (measuring agents only, with noise); the
  radio's receiving side (:class:`fleet.sim.receiver.Receiver`: range gate, loss, latency);
* **onboard software**, every radio period: the distributed estimator of the target (3.3)
  (consensus over the neighbours' received estimates, then the local steady-state Kalman
  update); at ``substeps`` steps per tick: the virtual ideal agent (3.8) driven by
  Olfati-Saber's Algorithm 2 (3.6) on the neighbours' virtual agents, and the controller
  that makes the real agent follow it: L1 state feedback (3.10)-(3.13), the ideal law
  applied directly (``naive``, Section 3.5.1: the agents broadcast their real states) or
  a conventional PD loop on the same virtual agent (``pd``).

The agent knows its own position and velocity (the thesis assumes it); ground truth leaves
the node on the ``truth`` emulation topic as ``(x, y, heading of the velocity, speed, 0)``,
the meaning every vehicle's truth has. The runtime, transports, clock and launcher know
nothing of this kind: it registers its node kind, scenario table ``[agents]``, messages
(:mod:`fleet.wire.agents`), record columns and metrics here, and its views in
:mod:`fleet.recording.agents`.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import numpy as np

from fleet.analysis import metrics
from fleet.analysis.record import Record, register_observer
from fleet.control import l1_state as l1s
from fleet.control import olfati
from fleet.nodes import MAX_INDEX, register_vehicle
from fleet.scenario import Scenario, ScenarioError, register_section
from fleet.sim import consensus, streams
from fleet.sim import double_integrator as di
from fleet.sim.receiver import Receiver
from fleet.wire import keys
from fleet.wire import messages as m
from fleet.wire.agents import AgentState, AgentTelemetry

KIND = "agent"
NODE_ID0 = 2 + MAX_INDEX  # after the robots' node ids
ORDER = 2
STATS_EVERY_S = 1.0
CONTROLS = ("l1", "naive", "pd")
DYNAMICS = ("section-351", "ideal")


@dataclass(frozen=True)
class AgentsSpec:
    """The ``[agents]`` table: Chapter 3's agents, their controller and their estimator.

    Spacing ``d`` and the ideal agents' interaction range ``r'`` of Algorithm 2 are the
    scenario's ``flocking.r_d_m`` and ``flocking.r_i_m`` (the deviation-energy metric of
    both fleets uses them); the real range ``r`` is ``radio.range_m`` and the tracking bound
    rho of Theorems 2-4 is ``design.d_e_m``.
    """

    control: str = "l1"  # l1 | naive (the ideal law (3.6) on the real agent) | pd
    dynamics: str = "section-351"  # section-351 (the four agents of Section 3.5.1, in turn) | ideal
    eps: float = 0.1  # sigma-norm
    bump_h: float = 0.2  # rho_h
    phi_a: float = 5.0  # phi's a, b
    phi_b: float = 5.0
    c1_per_s2: float = 0.5  # navigational feedback
    c2_per_s: float = 0.5
    gamma: float = 1.0e4  # L1 adaptation gain (3.11)
    k_filter: float = 40.0  # K of D(s) = 1/s, C(s) = omega K / (s + omega K) (3.12)-(3.13)
    omega_diag: tuple[float, float] = (0.5, 2.0)  # projection box of omega_hat
    omega_offdiag: float = 0.2
    theta_bound_per_s: float = 1.0
    sigma_bound_mps2: float = 20.0
    pd_kp_per_s2: float = 100.0  # the conventional loop of control = "pd"
    pd_kd_per_s: float = 20.0
    init_vx_mps: tuple[float, float] = (-1.0, 1.0)  # start velocities, uniform in this box
    init_vy_mps: tuple[float, float] = (-1.0, 1.0)
    estimate: bool = True  # false: every agent is told the target's true state
    blind: tuple[int, ...] = ()  # agents that cannot measure the target
    blind_near_m: float = 4.0  # a blind agent starts this close to a measuring one (at most)
    fix_std_m: float = 0.5  # std of each coordinate of a measurement of the target
    model_psd_m2ps3: float = 0.05  # the estimators' target model (3.2)
    guess_std_m: float = 20.0  # initial estimate: the agent's own position, this uncertain
    guess_speed_std_mps: float = 5.0


def _validate(a: AgentsSpec) -> None:
    def need(ok: bool, msg: str) -> None:
        if not ok:
            raise ScenarioError(f"agents.{msg}")

    need(a.control in CONTROLS, f"control must be one of {', '.join(CONTROLS)}; got '{a.control}'")
    need(a.dynamics in DYNAMICS, f"dynamics must be one of {', '.join(DYNAMICS)}; got '{a.dynamics}'")
    need(a.eps > 0 and 0 < a.bump_h < 1 and 0 < a.phi_a <= a.phi_b, "need eps > 0, 0 < bump_h < 1, 0 < phi_a <= phi_b")
    need(a.c1_per_s2 > 0 and a.c2_per_s > 0, "c1_per_s2 and c2_per_s must be > 0")
    need(a.gamma > 0 and a.k_filter > 0, "gamma and k_filter must be > 0")
    need(0 < a.omega_diag[0] <= a.omega_diag[1], "omega_diag must be [low, high] with 0 < low <= high")
    need(a.omega_offdiag >= 0 and a.theta_bound_per_s >= 0 and a.sigma_bound_mps2 > 0, "projection bounds must be >= 0")
    need(a.pd_kp_per_s2 > 0 and a.pd_kd_per_s > 0, "pd gains must be > 0")
    need(
        a.init_vx_mps[0] <= a.init_vx_mps[1] and a.init_vy_mps[0] <= a.init_vy_mps[1],
        "init_vx_mps/init_vy_mps must be [low, high]",
    )
    need(a.fix_std_m > 0 and a.model_psd_m2ps3 > 0, "fix_std_m and model_psd_m2ps3 must be > 0")
    need(a.guess_std_m > 0 and a.guess_speed_std_mps > 0 and a.blind_near_m > 0, "guess and blind_near values must be > 0")


def _check(s: Scenario) -> None:
    if s.run.vehicle != KIND:
        return
    a, n = s.agents, s.run.robots
    bad = [i for i in a.blind if not 0 <= i < n]
    if bad or len(set(a.blind)) != len(a.blind):
        raise ScenarioError(f"agents.blind: ids must be distinct agents 0..{n - 1}, got {list(a.blind)}")
    if a.estimate and len(a.blind) == n:
        raise ScenarioError("agents.blind: at least one agent must measure the target (else nothing converges)")
    if a.blind and a.blind_near_m < s.arena.init_min_separation_m:
        raise ScenarioError("agents.blind_near_m must be >= arena.init_min_separation_m")
    r, r_i, rho = s.radio.range_m, s.flocking.r_i_m, s.design.d_e_m
    if r_i > r - 2 * rho:  # Theorem 4
        raise ScenarioError(
            f"Theorem 4 needs r' <= r - 2 rho: flocking.r_i_m {r_i:g} > radio.range_m {r:g} - 2 * design.d_e_m {rho:g}"
        )
    if a.control == "l1":
        try:
            l1_norm_bound(s)
        except ValueError as exc:
            raise ScenarioError(f"agents: {exc}") from None


register_section(KIND + "s", AgentsSpec, _validate, _check)


# ----------------------------------------------------------------------------- design


def flock_params(s: Scenario) -> olfati.FlockParams:
    """Algorithm 2's parameters: d = flocking.r_d_m, its range r' = flocking.r_i_m."""
    a = s.agents
    return olfati.FlockParams(
        d_m=s.flocking.r_d_m,
        r_m=s.flocking.r_i_m,
        eps=a.eps,
        h=a.bump_h,
        a=a.phi_a,
        b=a.phi_b,
        c1=a.c1_per_s2,
        c2=a.c2_per_s,
    )


def _l1_key(s: Scenario) -> tuple[float, ...]:
    a = s.agents
    return (a.c1_per_s2, a.c2_per_s, a.gamma, a.k_filter, *a.omega_diag, a.omega_offdiag, a.theta_bound_per_s, a.sigma_bound_mps2)


@functools.cache
def _l1(key: tuple[float, ...]) -> tuple[l1s.L1StateParams, float]:
    c1, c2, gamma, k, lo, hi, off, th, sg = key
    p = l1s.design(
        c1=c1, c2=c2, gamma=gamma, k=k, omega_diag=(lo, hi), omega_offdiag=off, theta_bound_per_s=th, sigma_bound_mps2=sg
    )
    return p, l1s.check_l1_condition(p)


def l1_params(s: Scenario) -> l1s.L1StateParams:
    return _l1(_l1_key(s))[0]


def l1_norm_bound(s: Scenario) -> float:
    """||G||_L1 L of (3.14) at the worst vertex of the omega box (< 1, or ValueError)."""
    return _l1(_l1_key(s))[1]


def dynamics(s: Scenario, i: int) -> di.AgentParams:
    """Agent i's unknown omega, theta, sigma (3.1)."""
    if s.agents.dynamics == "ideal":
        return di.AgentParams()
    return di.section_351_agents()[i % 4]


def measuring(s: Scenario, i: int) -> bool:
    return s.agents.estimate and i not in s.agents.blind


def initial_states(s: Scenario, seed: int) -> list[tuple[float, float, float, float]]:
    """Start ``(x, y, vx, vy)`` of every agent: measuring agents uniform in the arena's start
    box, ``init_min_separation_m`` apart and clear of the target; a blind agent within
    ``blind_near_m`` of the measuring agent it is paired with (Section 3.5.2: blind agents
    are initialised close to some measuring agents); velocities uniform in ``init_vx_mps`` x ``init_vy_mps``."""
    rng = streams.agent_start(seed)
    a, ar = s.agents, s.arena
    n = s.run.robots
    tx, ty = s.target.start_xy_m
    pos: dict[int, tuple[float, float]] = {}
    seeing = [i for i in range(n) if i not in a.blind]

    def clear(x: float, y: float) -> bool:
        return math.hypot(x - tx, y - ty) >= ar.init_min_target_distance_m and all(
            math.hypot(x - px, y - py) >= ar.init_min_separation_m for px, py in pos.values()
        )

    tries = 0
    while len(pos) < len(seeing) and tries < 200_000:
        tries += 1
        x, y = float(rng.uniform(*ar.init_x_m)), float(rng.uniform(*ar.init_y_m))
        if clear(x, y):
            pos[seeing[len(pos)]] = (x, y)
    for j, i in enumerate(sorted(a.blind)):
        host = pos[seeing[j % len(seeing)]]
        for _ in range(200_000):
            rr = float(rng.uniform(ar.init_min_separation_m, a.blind_near_m))
            ang = float(rng.uniform(-math.pi, math.pi))
            x, y = host[0] + rr * math.cos(ang), host[1] + rr * math.sin(ang)
            if clear(x, y):
                pos[i] = (x, y)
                break
    if len(pos) < n:
        raise ValueError(f"cannot place {n} agents {ar.init_min_separation_m} m apart in the start box")
    vx, vy = rng.uniform(*a.init_vx_mps, size=n), rng.uniform(*a.init_vy_mps, size=n)
    return [(*pos[i], float(vx[i]), float(vy[i])) for i in range(n)]


def start_poses(s: Scenario, seed: int) -> list[tuple[float, float, float]]:
    return [(x, y, math.atan2(vy, vx)) for x, y, vx, vy in initial_states(s, seed)]


def facts(s: Scenario, seed: int, i: int) -> dict[str, object]:
    p = dynamics(s, i)
    return {"omega": p.omega.ravel().tolist(), "theta_per_s": p.theta_per_s.ravel().tolist(), "measuring": [measuring(s, i)]}


# ----------------------------------------------------------------------------- the node


def _tri(p: np.ndarray) -> tuple[float, ...]:
    return tuple(float(p[i, j]) for i in range(4) for j in range(i, 4))


def _untri(msg: AgentState) -> np.ndarray:
    v = iter([msg.p00, msg.p01, msg.p02, msg.p03, msg.p11, msg.p12, msg.p13, msg.p22, msg.p23, msg.p33])
    p = np.zeros((4, 4))
    for i in range(4):
        for j in range(i, 4):
            p[i, j] = p[j, i] = next(v)
    return p


@dataclass
class _Heard:
    """A neighbour's newest broadcast: its virtual agent and its estimate (prior) at ``t``."""

    t: float
    q: np.ndarray
    p: np.ndarray
    est: np.ndarray
    cov: np.ndarray
    degree: int


@dataclass
class _Estimate:
    """The agent's estimate of the target (3.3): mean and covariance at time ``t``."""

    t: float
    xi: np.ndarray
    cov: np.ndarray
    degree: int = 0
    used: list[int] = field(default_factory=list)


class AgentNode:
    kind = KIND

    def __init__(self, s: Scenario, index: int, seed: int = 0):
        self.s, self.id, self.seed = s, index, seed
        self.name = f"{KIND}/{index}"
        a = self.a = s.agents
        self.h = s.h
        self.params = dynamics(s, index)
        self.fp = flock_params(s)
        x, y, vx, vy = initial_states(s, seed)[index]
        self.q, self.p = np.array([x, y]), np.array([vx, vy])
        self.measuring = measuring(s, index)
        self.fix_rng = streams.target_fix(seed, index)
        self.est_p = consensus.EstimatorParams(s.radio.period_s, a.model_psd_m2ps3, a.fix_std_m**2 if self.measuring else None)
        guess = np.diag([a.guess_std_m**2] * 2 + [a.guess_speed_std_mps**2] * 2)
        self.est = _Estimate(0.0, np.array([x, y, 0.0, 0.0]), guess)
        self.target: m.TargetState | None = None
        self.cascade = a.control != "naive"
        # the virtual ideal agent starts at the real agent's state (Section 3.4.1)
        self.q_id, self.p_id = self.q.copy(), self.p.copy()
        self.u = np.zeros(2)
        self.l1p = l1_params(s) if a.control == "l1" else None
        self.pdp = l1s.PDParams(a.c1_per_s2, a.c2_per_s, a.pd_kp_per_s2, a.pd_kd_per_s)
        self.ctrl: l1s.L1State | None = None
        self.integral = np.zeros(2)
        self.radio = Receiver(s.radio, s.run.tick_s, index, seed, x, y)
        self.radio_every = max(1, int(round(s.radio.period_s / s.run.tick_s)))
        self.stats_every = max(1, int(round(STATS_EVERY_S / s.run.tick_s)))
        self.heard: dict[int, _Heard] = {}
        self.subscriptions = (keys.AGENT_STATES, keys.TARGET, keys.IMPAIR)

    def area_for(self, published_tick: int):  # noqa: ANN201 - see fleet.sim.receiver
        return self.radio.area_for(published_tick)

    # ------------------------------------------------------------------ target

    def _target_at(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """The target's position and velocity at ``t`` as the software believes them."""
        if self.a.estimate:
            e = self.est
            return e.xi[:2] + e.xi[2:] * (t - e.t), e.xi[2:]
        tg = self.target
        if tg is None:
            return np.array(self.s.target.start_xy_m, dtype=float), np.zeros(2)
        v = np.array([tg.v * math.cos(tg.theta), tg.v * math.sin(tg.theta)])
        return np.array([tg.x, tg.y]) + v * (t - tg.t_s), v

    def _estimate(self, t: float) -> None:
        """One period of (3.3) at ``t``: consensus on the neighbours' priors, then (measuring
        agents) the local steady-state Kalman update with this period's measurement."""
        ep, e = self.est_p, self.est
        f = di.target_transition(t - e.t) if t > e.t else np.eye(4)
        prior = f @ e.xi
        cov = f @ e.cov @ f.T + (di.target_noise_cov(self.a.model_psd_m2ps3, t - e.t) if t > e.t else 0.0)
        nbs = sorted(self.heard.items())
        deg = len(nbs)
        recv, covs, w = [], [], []
        for _, nb in nbs:
            fj = di.target_transition(t - nb.t) if t > nb.t else np.eye(4)
            recv.append(fj @ nb.est)
            covs.append(fj @ nb.cov @ fj.T)
            w.append(1.0 / (1.0 + max(deg, nb.degree)))  # Metropolis weights
        xbar = consensus.consensus(prior, recv, w)  # f_con (3.3)
        pbar = (1.0 - sum(w)) * cov + sum(wj * cj for wj, cj in zip(w, covs))
        if self.measuring and self.target is not None:
            tg = self.target
            y = np.array([tg.x, tg.y]) + self.a.fix_std_m * self.fix_rng.standard_normal(2)
            xbar = consensus.update(xbar, y, ep)  # f_local (3.3)
            ikc = np.eye(4) - ep.gain @ ep.c
            pbar = ikc @ pbar @ ikc.T + ep.gain @ ep.r @ ep.gain.T
        self.est = _Estimate(t, xbar, 0.5 * (pbar + pbar.T), deg, [j for j, _ in nbs])

    def _reframe(self, shift: np.ndarray) -> None:
        """The target estimate moved by ``shift``: the relative state (3.9) the L1 loop sees
        moves by ``-shift`` although the agent did not; move the predictor (3.10) and the last
        measurement with it so that the prediction error x_tilde is that of the agent alone."""
        c = self.ctrl
        if c is not None:
            self.ctrl = l1s.L1State(c.x_hat - shift, c.omega_hat, c.vartheta_hat, c.sigma_hat, c.u, c.x - shift, c.started)

    # ------------------------------------------------------------------ tick

    def tick(self, k: int, inbox: list[m.Message]) -> list[m.Message]:
        s = self.s
        t0 = k * s.run.tick_s
        for msg in inbox:
            if isinstance(msg, AgentState):
                self.radio.hear(k, msg, float(self.q[0]), float(self.q[1]))
            elif isinstance(msg, m.TargetState):
                self.target = msg
            elif isinstance(msg, m.Impair):
                self.radio.impair(msg)
        for msg in self.radio.due(k):
            old = self.heard.get(msg.robot_id)
            if old is None or msg.t_s > old.t:
                self.heard[msg.robot_id] = _Heard(
                    msg.t_s,
                    np.array([msg.x, msg.y]),
                    np.array([msg.vx, msg.vy]),
                    np.array([msg.est_x, msg.est_y, msg.est_vx, msg.est_vy]),
                    _untri(msg),
                    msg.degree,
                )
        timeout = s.radio.neighbour_timeout_s
        for j in [j for j, nb in self.heard.items() if t0 - nb.t > timeout]:
            del self.heard[j]
        if self.a.estimate and k % self.radio_every == 0:
            before = np.concatenate(self._target_at(t0))
            self._estimate(t0)
            self._reframe(np.concatenate(self._target_at(t0)) - before)
        nbs = [nb for _, nb in sorted(self.heard.items())]
        qn0 = np.array([nb.q for nb in nbs]).reshape(-1, 2)
        pn = np.array([nb.p for nb in nbs]).reshape(-1, 2)
        tn = np.array([nb.t for nb in nbs])
        for j in range(s.run.substeps):
            t = t0 + j * self.h
            self._step(t, qn0 + pn * (t - tn)[:, None], pn)
        self.radio.follow(k, float(self.q[0]), float(self.q[1]))
        return self._publish(k + 1)

    def _step(self, t: float, qn: np.ndarray, pn: np.ndarray) -> None:
        """One onboard step of length h at ``t``: Algorithm 2 on the virtual agent (3.6)/(3.8),
        the controller, the agent (3.1). Neighbours are extrapolated at constant velocity."""
        h, a = self.h, self.a
        qt, pt = self._target_at(t)
        q_ref, p_ref = (self.q_id, self.p_id) if self.cascade else (self.q, self.p)
        r = olfati.reference_input(q_ref, p_ref, qn, pn, self.fp) if len(qn) else np.zeros(2)  # r_id (3.8)
        x = np.concatenate([self.q - qt, self.p - pt])  # relative state (3.9)
        x_id = np.concatenate([self.q_id - qt, self.p_id - pt])
        if a.control == "l1":
            if self.ctrl is None:
                self.ctrl = l1s.init(self.l1p, x)
            u, self.ctrl = l1s.step(self.ctrl, x, r, self.l1p, h)  # (3.10)-(3.13)
        elif a.control == "pd":
            u, st = l1s.pd_step(l1s.PDState(x_id, self.integral), x, r, self.pdp, h)
            self.integral = st.integral_ms
        else:
            u = l1s.naive_control(x, r, a.c1_per_s2, a.c2_per_s)  # (3.6) on the real agent
        self.u = u
        if self.cascade:  # the virtual ideal agent (3.8), exact over the step with r held
            x_id = l1s.reference_step(x_id, r, a.c1_per_s2, a.c2_per_s, h)
            qt1, pt1 = self._target_at(t + h)
            self.q_id, self.p_id = x_id[:2] + qt1, x_id[2:] + pt1
        st = di.step(di.AgentState(self.q, self.p), u, t, self.params, h)  # (3.1)
        self.q, self.p = np.array(st.q_m), np.array(st.p_mps)
        if not self.cascade:
            self.q_id, self.p_id = self.q, self.p

    def _publish(self, k1: int) -> list[m.Message]:
        t1 = k1 * self.s.run.tick_s
        (x, y), (vx, vy) = self.q, self.p
        out: list[m.Message] = []
        e = self.est
        f = di.target_transition(t1 - e.t)
        prior = f @ e.xi
        if k1 % self.radio_every == 0:
            cov = f @ e.cov @ f.T + di.target_noise_cov(self.a.model_psd_m2ps3, t1 - e.t)
            q_b, p_b = (self.q_id, self.p_id) if self.cascade else (self.q, self.p)
            out.append(
                AgentState(
                    self.id,
                    k1,
                    t1,
                    float(q_b[0]),
                    float(q_b[1]),
                    float(p_b[0]),
                    float(p_b[1]),
                    *(float(v) for v in prior),
                    *_tri(cov),
                    e.degree,
                    float(x),
                    float(y),
                )  # fmt: skip
            )
            self.radio.counts["sent"] += 1
        out.append(m.Truth(self.id, k1, t1, float(x), float(y), math.atan2(vy, vx), math.hypot(vx, vy), 0.0))
        sig = self.ctrl.sigma_hat if self.ctrl is not None else np.zeros(2)
        est_now = prior if self.a.estimate else np.concatenate(self._target_at(t1))
        c = e.cov
        out.append(
            AgentTelemetry(
                self.id,
                k1,
                t1,
                float(self.q_id[0]),
                float(self.q_id[1]),
                float(self.p_id[0]),
                float(self.p_id[1]),
                float(self.u[0]),
                float(self.u[1]),
                float(sig[0]),
                float(sig[1]),
                *(float(v) for v in est_now),
                float(c[0, 0]),
                float(c[0, 1]),
                float(c[1, 1]),
                len(self.heard),
                self.measuring,
            )  # fmt: skip
        )
        if k1 % self.stats_every == 0:
            out.append(self.radio.stats(k1))
        return out

    def finish(self) -> list[m.Message]:
        return [self.radio.stats(-1)]


# ----------------------------------------------------------------------------- record, metrics


def _observe(rec: Record, msg: AgentTelemetry) -> bool:
    k, i = msg.tick, msg.robot_id
    if not rec.in_run(k, i):
        return False
    rec.sim[k, i] = (msg.x_id, msg.y_id, math.atan2(msg.vy_id, msg.vx_id), math.hypot(msg.vx_id, msg.vy_id), 0.0)
    rec.cmd[k, i] = (msg.u_x, msg.u_y, msg.sigma_x, msg.sigma_y)
    rec.channel("target_estimate", 4)[k, i] = (msg.est_x, msg.est_y, msg.est_vx, msg.est_vy)
    rec.channel("target_estimate_cov", 3)[k, i] = (msg.est_pxx, msg.est_pxy, msg.est_pyy)
    rec.channel("measuring", 1)[k, i] = float(msg.measuring)
    return True


register_observer(AgentTelemetry, _observe)

CONVERGED_M = 1.0  # an estimate within this of the target's position has converged


def estimate_metrics(rec: Record) -> dict[str, float | int]:
    """How well the agents knew the target (3.3): position error of every agent's
    estimate, split by measuring and blind agents, and the consensus disagreement
    (mean distance of the agents' position estimates from their mean).

    ``target_estimate_converged_s``: the first time after which every agent's estimate stays
    within :data:`CONVERGED_M` of the target (inf if never).
    """
    est = rec.extra.get("target_estimate")
    if est is None or not rec.s.agents.estimate:  # agents told the target estimate nothing
        return {}
    s = rec.s
    err = np.linalg.norm(est[1:, :, :2] - rec.target[1:, None, :2], axis=-1)  # (ticks, agents)
    meas = rec.extra["measuring"][1:, :, 0]
    kf = max(0, len(err) - int(round(metrics.FINAL_WINDOW_S / s.run.tick_s)))
    mean_est = np.nanmean(est[1:, :, :2], axis=1, keepdims=True)
    disagree = np.nanmean(np.linalg.norm(est[1:, :, :2] - mean_est, axis=-1), axis=1)
    worst = np.nanmax(np.nan_to_num(err, nan=-np.inf), axis=1)
    outside = np.nonzero(worst > CONVERGED_M)[0]
    conv = (
        math.inf
        if len(outside) and outside[-1] == len(worst) - 1
        else (0.0 if not len(outside) else (outside[-1] + 2) * s.run.tick_s)
    )
    blind_cols = np.nanmax(meas, axis=0) < 0.5
    out: dict[str, float | int] = {
        "target_estimate_error_rms_m": float(np.sqrt(np.nanmean(err**2))),
        "target_estimate_final_error_m": float(np.nanmean(err[kf:])),
        "target_estimate_final_error_max_m": float(np.nanmax(err[kf:])),
        "target_estimate_converged_s": float(conv),
        "consensus_disagreement_final_m": float(np.nanmean(disagree[kf:])),
        "consensus_disagreement_max_m": float(np.nanmax(disagree)),
    }
    if blind_cols.any():
        out["target_estimate_final_error_blind_m"] = float(np.nanmean(err[kf:][:, blind_cols]))
    if (~blind_cols).any():
        out["target_estimate_final_error_measuring_m"] = float(np.nanmean(err[kf:][:, ~blind_cols]))
    return out


metrics.register_metrics(estimate_metrics)

register_vehicle(KIND, AgentNode, NODE_ID0, ORDER, start_poses, facts)
