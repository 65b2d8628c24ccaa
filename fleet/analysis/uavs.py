"""The Chapter 2 UAVs in the record of a run, and their metrics.

The observer writes what a UAV's software reports (:class:`fleet.wire.uavs.UAVTelemetry`)
into the record's channels; the metrics are computed from the record alone, the geometry
from the true states (the same numbers over Zenoh and in-process):

* **range** ``rho_i = |q_i - q_t|`` against ``rho_di``; **eta_r**, the angle from the
  LOS's normal to the UAV's velocity relative to the target (``eta`` for a static target),
  the angle (2.16), (2.25) and (2.29) drive to 0;
* **final**: over the last :func:`final_window_s` (two orbit periods, at least
  :data:`fleet.analysis.metrics.FINAL_WINDOW_S`, at most half the run); **settled**: the
  first time after which every |rho_i - rho_di| stays within :data:`SETTLED_FRACTION` of
  rho_di (every phase error within :data:`PHASE_SETTLED_DEG`) to the end, inf if never;
* **estimation** (2.8)-(2.12): ``|omega_e(t_c) - omega(t_c)|`` at each frame's capture time
  against Theorem 1's bound, with ``mu = max |omega|`` and ``d = max |omega'|`` of the
  recorded target and the initial error ``|omega(t_0) - omega_hat_0|`` (omega_hat_0 = 0);
  ``after the transient``: from ``5 / c`` after the first frame (e^-5 of C(s)'s transient
  left);
* **phase** (2.32), string topology: ``theta_{i+1} - theta_i - theta_d(i+1)i`` for each
  link of the string, wrapped, in degrees.
"""

from __future__ import annotations

import math

import numpy as np

from fleet.analysis import metrics
from fleet.analysis.record import Record, register_observer
from fleet.control import uav_estimator as E
from fleet.control.unicycle import wrap_array
from fleet.scenario import Scenario
from fleet.wire.uavs import UAVTelemetry

KIND = "uav"
SETTLED_FRACTION = 0.02
PHASE_SETTLED_DEG = 2.0
TRANSIENT_BANDWIDTHS = 5.0  # the estimate's transient: 5 / c


def _observe(rec: Record, msg: UAVTelemetry) -> bool:
    k, i = msg.tick, msg.robot_id
    if not rec.in_run(k, i):
        return False
    seen = msg.fix_age_s >= 0 or msg.range_est > 0
    rec.channel("uav_command", 4)[k, i] = (msg.speed, msg.turn_rate, msg.eta, msg.phase_error)
    rec.channel("uav_seen", 4)[k, i] = (msg.range_est, msg.theta_est, msg.target_x, msg.target_y) if seen else (np.nan,) * 4
    est = (msg.est_t_s, msg.omega_e_x, msg.omega_e_y, msg.omega_hat_x, msg.omega_hat_y, msg.x_tilde)
    rec.channel("uav_estimate", 6)[k, i] = est if msg.est_t_s >= 0 else (np.nan,) * 6
    rec.channel("uav_neighbours", 1)[k, i] = msg.neighbours
    rec.channel("uav_frames_lost", 1)[k, i] = msg.frames_lost
    return True


register_observer(UAVTelemetry, _observe)


# ----------------------------------------------------------------------------- geometry


def value_of(values: tuple[float, ...], i: int) -> float:
    """UAV i's value of a ``[uavs]`` list (one value for every UAV, or one per UAV)."""
    return values[0] if len(values) == 1 else values[i]


def per_uav(values: tuple[float, ...], n: int) -> np.ndarray:
    return np.array([value_of(values, i) for i in range(n)], dtype=float)


def geometry(rec: Record) -> dict[str, np.ndarray]:
    """``rho``, ``theta`` (LOS from north, clockwise), ``eta_r`` of every UAV at every tick."""
    q, tg = rec.truth[:, :, :2], rec.target
    d = tg[:, None, :2] - q
    theta = np.arctan2(d[..., 0], d[..., 1])
    heading, speed = rec.truth[:, :, 2], rec.truth[:, :, 3]
    vt = tg[:, 3:4] * np.stack([np.cos(tg[:, 2]), np.sin(tg[:, 2])], axis=-1)
    rv = speed[..., None] * np.stack([np.cos(heading), np.sin(heading)], axis=-1) - vt[:, None, :]
    psi_r = np.arctan2(rv[..., 0], rv[..., 1])
    # at tick 0 the record holds the start pose with speed 0: take the velocity's heading then
    psi_r[0] = 0.5 * np.pi - heading[0]
    return {"rho": np.linalg.norm(d, axis=-1), "theta": theta, "eta_r": wrap_array(psi_r - theta + 0.5 * np.pi)}


def final_window_s(rec: Record) -> float:
    u, n = rec.s.uavs, rec.s.run.robots
    period = float(np.max(2 * np.pi * per_uav(u.desired_ranges_m, n) / per_uav(u.speeds_mps, n)))
    return min(max(metrics.FINAL_WINDOW_S, 2 * period), 0.5 * rec.s.run.duration_s)


def settled_s(ok: np.ndarray, tick_s: float) -> float:
    """The first time after which ``ok`` (per tick, every UAV) holds to the end (inf if not at the end)."""
    bad = np.nonzero(~ok)[0]
    if not len(bad):
        return 0.0
    return math.inf if bad[-1] == len(ok) - 1 else float((bad[-1] + 1) * tick_s)


def phase_errors_deg(rec: Record, theta: np.ndarray) -> np.ndarray:
    """(ticks, N - 1): the error of each link i, i+1 of the string (2.32)."""
    ph = np.radians(np.array(rec.s.uavs.phases_deg, dtype=float))
    return np.degrees(wrap_array(theta[:, 1:] - theta[:, :-1] - (ph[1:] - ph[:-1])))


# ----------------------------------------------------------------------------- Theorem 1


def estimate_errors(rec: Record, i: int) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """UAV i's estimator, one sample per frame: capture times, |omega_e - omega| and omega_e."""
    est = rec.extra.get("uav_estimate")
    if est is None:
        return None
    a = est[:, i]
    a = a[np.isfinite(a[:, 0])]
    if not len(a):
        return None
    _, first = np.unique(a[:, 0], return_index=True)
    a = a[np.sort(first)]
    t_rec = np.arange(len(rec.target)) * rec.s.run.tick_s
    w = target_velocity(rec)
    wx, wy = np.interp(a[:, 0], t_rec, w[:, 0]), np.interp(a[:, 0], t_rec, w[:, 1])
    return a[:, 0], np.hypot(a[:, 1] - wx, a[:, 2] - wy), a[:, 1:3]


def target_velocity(rec: Record) -> np.ndarray:
    """omega(t) = V_t [sin psi_t, cos psi_t] (2.6): the target's (east, north) velocity."""
    tg = rec.target
    return tg[:, 3:4] * np.stack([np.cos(tg[:, 2]), np.sin(tg[:, 2])], axis=-1)


def target_bounds(rec: Record) -> tuple[float, float]:
    """``mu`` and ``d`` of (2.7) for the recorded target: max |omega| and max |omega'|."""
    w = target_velocity(rec)
    mu = float(np.nanmax(np.linalg.norm(w, axis=-1)))
    d = float(np.nanmax(np.linalg.norm(np.diff(w, axis=0), axis=-1))) / rec.s.run.tick_s if len(w) > 1 else 0.0
    return mu, d


def target_motion_bounds(s: Scenario) -> tuple[float, float]:
    """``mu`` and ``d`` of (2.7) from the scenario's target (the views' bound, known before
    the run): a straight path ``(V, 0)``, the weaving path ``(V + |A|, hypot(|A| W, (V + |A|) |B|))``;
    a path that turns in an instant (waypoints, a heading schedule) has no ``d`` (inf)."""
    tg = s.target
    mu = tg.speed_mps + abs(tg.speed_wave_mps)
    if tg.waypoints_m or tg.heading_schedule:
        return mu, math.inf
    return mu, math.hypot(abs(tg.speed_wave_mps) * tg.wave_radps, mu * abs(tg.turn_wave_radps))


def theorem1_bound(rec: Record, t_s: np.ndarray) -> np.ndarray:
    """Theorem 1's bound at the capture times ``t_s`` of one UAV (from its first frame)."""
    p = rec.s.uavs.estimator
    mu, d = target_bounds(rec)
    w = target_velocity(rec)
    t_rec = np.arange(len(w)) * rec.s.run.tick_s
    w0 = math.hypot(np.interp(t_s[0], t_rec, w[:, 0]), np.interp(t_s[0], t_rec, w[:, 1]))
    return np.asarray(E.estimation_error_bound(t_s - t_s[0], p, mu, d, w0))


# ----------------------------------------------------------------------------- metrics


# the Chapter 4 flocking metrics that say nothing of UAVs orbiting a target: a UAV has no virtual
# simulator to track (its guidance law drives it), it circles the target instead of matching
# its velocity, and the flocking lattice's deviation energy is not its formation (the phase
# errors are); NaN (null in JSON): does not apply, rather than a number that reads as a result
NOT_APPLICABLE = (
    "min_simulator_distance_m",
    "max_tracking_error_m",
    "rms_tracking_error_m",
    "final_speed_mismatch_mps",
    "final_heading_mismatch_rad",
    "final_velocity_mismatch_mps",
    "final_deviation_energy",
    "mean_deviation_energy",
)


def uav_metrics(rec: Record) -> dict[str, float | int]:
    s = rec.s
    if s.run.vehicle != KIND:
        return {}
    u, n, tick = s.uavs, s.run.robots, s.run.tick_s
    g = geometry(rec)
    rho_d = per_uav(u.desired_ranges_m, n)
    err = np.abs(g["rho"] - rho_d)
    kf = max(1, len(err) - int(round(final_window_s(rec) / tick)))
    with np.errstate(invalid="ignore"):
        ok = np.all(np.nan_to_num(err, nan=np.inf) <= SETTLED_FRACTION * rho_d, axis=1)
    out: dict[str, float | int] = dict.fromkeys(NOT_APPLICABLE, math.nan)
    out |= {
        "uav_final_window_s": (len(err) - kf) * tick,
        "uav_range_error_final_m": float(np.nanmax(np.nanmean(err[kf:], axis=0))),
        "uav_range_error_final_max_m": float(np.nanmax(err[kf:])),
        "uav_range_settled_s": settled_s(ok, tick),
        "uav_eta_r_final_max_deg": float(np.degrees(np.nanmax(np.abs(g["eta_r"][kf:])))),
        "uav_min_range_m": float(np.nanmin(g["rho"])),
    }
    lost = rec.extra.get("uav_frames_lost")
    if lost is not None and np.isfinite(lost).any():
        out["uav_frames_lost"] = int(np.nansum(np.nanmax(lost[..., 0], axis=0)))
    seen = rec.extra.get("uav_seen")
    if seen is not None and np.isfinite(seen[kf:, :, 2]).any():
        pos_err = np.linalg.norm(seen[:, :, 2:4] - rec.target[:, None, :2], axis=-1)
        out["uav_target_position_error_final_m"] = float(np.nanmax(np.nanmean(pos_err[kf:], axis=0)))
    t_end = (len(err) - 1) * tick
    c = u.estimator.filter_bandwidth_radps
    worst_final = worst_after = margin = -math.inf  # (nan below when no frame qualifies)
    violations, samples = 0, 0
    for i in range(n):
        got = estimate_errors(rec, i)
        if got is None:
            continue
        t_c, e, _ = got
        bound = theorem1_bound(rec, t_c)
        late = t_c >= t_end - (len(err) - kf) * tick
        after = t_c - t_c[0] >= TRANSIENT_BANDWIDTHS / c
        if late.any():
            worst_final = max(worst_final, float(np.mean(e[late])))
        if after.any():
            worst_after = max(worst_after, float(np.max(e[after])))
        margin = max(margin, -float(np.min(bound - e)))  # the worst excess over the bound
        violations += int(np.sum(e > bound))
        samples += len(e)
    if samples:
        mu, d = target_bounds(rec)
        p = u.estimator
        out.update(
            {
                "uav_velocity_error_final_mps": worst_final if worst_final > -math.inf else math.nan,
                "uav_velocity_error_after_transient_max_mps": worst_after if worst_after > -math.inf else math.nan,
                "uav_theorem1_precision_mps": float(E.estimation_error_bound(math.inf, p, mu, d, 0.0)),
                "uav_theorem1_worst_excess_mps": margin,  # < 0: inside the bound at every frame
                "uav_theorem1_violations": violations,
                "uav_estimator_frames": samples,
            }
        )
    if u.law == "cooperative" and n > 1:
        pe = np.abs(phase_errors_deg(rec, g["theta"]))
        with np.errstate(invalid="ignore"):
            pok = np.all(np.nan_to_num(pe, nan=np.inf) <= PHASE_SETTLED_DEG, axis=1)
        out.update(
            {
                "uav_phase_error_final_deg": float(np.nanmax(np.nanmean(pe[kf:], axis=0))),
                "uav_phase_error_final_max_deg": float(np.nanmax(pe[kf:])),
                "uav_phase_error_rms_final_deg": float(np.sqrt(np.nanmean(pe[kf:] ** 2))),
                "uav_phase_settled_s": settled_s(pok, tick),
            }
        )
    return out


metrics.register_metrics(uav_metrics)
