"""Metrics of a run, computed from its recorded states only (:class:`fleet.analysis.record.Record`).

Definitions (all distances in metres, centre to centre):

* **collision**: physical contact, two robots closer than twice the body radius (robot and
  target: closer than the sum of their radii), counted as *events*: a pair entering
  contact counts once, however long it stays;
* **tracking error**: ||q_i - q_s^i|| between a robot and its own simulator; max and RMS
  over all robots and ticks after ``run.transient_s``;
* **final speed / heading mismatch**: mean of |v_i - v_t| and |theta_i - theta_t| over all
  robots and over the last ``FINAL_WINDOW_S`` seconds; **final velocity mismatch**: mean of
  ||p_i - p_t|| (velocity vectors) over the same window;
* **link breaks**: times a pair within radio range drifts out of it, sampled every radio
  period after ``run.transient_s`` (Fig. 3.5: "a formed link breaks");
* **components**: connected components of the communication graph (physical distance
  <= radio range) at the last tick;
* **deviation energy** (Olfati-Saber 2006): E = sum over edges (||q_i - q_j|| - r_d)^2 /
  (|edges| + 1), edges of the proximity graph at the interaction range r';
* **relative connectivity**: rank(L) / (N - 1) = (N - components) / (N - 1);
* **re-forming** (runs with scheduled faults, :mod:`fleet.scenario.faults`): from the end of
  the last fault (a window's end, a restart's or kill's tick), the time until the robots
  that run are one component for good (to the run's end), sampled every radio period;
  NaN if they never are.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree
from scipy.spatial.distance import pdist

from fleet import plugins
from fleet.analysis.estimation import estimation_summary
from fleet.analysis.record import Record
from fleet.control.unicycle import wrap_array
from fleet.scenario import faults

FINAL_WINDOW_S = 5.0


def pairwise(q: np.ndarray) -> np.ndarray:
    """(ticks, N, 2) positions -> (ticks, N(N-1)/2) distances, pairs in ``pdist`` order."""
    return np.stack([pdist(qk) for qk in q]) if q.shape[1] > 1 else np.full((len(q), 0), np.inf)


def contact_events(dist: np.ndarray, contact: float) -> int:
    """Number of times a pair enters contact; ``dist`` is (ticks, pairs...)."""
    inside = np.nan_to_num(dist, nan=np.inf) < contact
    start = inside[0]
    entries = inside[1:] & ~inside[:-1]
    return int(start.sum() + entries.sum())


def components(q: np.ndarray, range_m: float) -> int:
    alive = q[~np.isnan(q).any(axis=1)]
    n = len(alive)
    if n == 0:
        return 0
    pairs = cKDTree(alive).query_pairs(range_m, output_type="ndarray")
    g = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    return int(connected_components(g, directed=False)[0])


def reform_time_s(comps: list[int], every_s: float) -> float:
    """Time from the first sample until the components are 1 for good (NaN: not at the end)."""
    if not comps or comps[-1] != 1:
        return math.nan
    split = [i for i, c in enumerate(comps) if c != 1]
    return 0.0 if not split else (split[-1] + 1) * every_s


def deviation_energy(q: np.ndarray, r_i: float, r_d: float) -> float:
    alive = q[~np.isnan(q).any(axis=1)]
    pairs = cKDTree(alive).query_pairs(r_i, output_type="ndarray")
    if len(pairs) == 0:
        return 0.0
    d = np.linalg.norm(alive[pairs[:, 0]] - alive[pairs[:, 1]], axis=1)
    return float(np.sum((d - r_d) ** 2) / (len(pairs) + 1))


Metrics = Callable[[Record], dict[str, float | int]]
_METRICS: list[Metrics] = []


def register_metrics(fn: Metrics) -> None:
    """Add a vehicle kind's own metrics: ``fn(rec)`` returns its keys (an empty dict for a
    record it has nothing to say about)."""
    _METRICS.append(fn)


def compute(rec: Record) -> dict[str, float | int | str]:
    s = rec.s
    tick = s.run.tick_s
    q = rec.truth[:, :, :2]
    qs = rec.sim[:, :, :2]
    N = q.shape[1]
    rr, ss = pairwise(q), pairwise(qs)
    rt = np.linalg.norm(q - rec.target[:, None, :2], axis=-1)
    contact_rr = 2 * s.arena.body_radius_m
    contact_rt = s.arena.body_radius_m + s.target.body_radius_m
    k0 = int(math.ceil(s.run.transient_s / tick))
    err = np.linalg.norm(q - qs, axis=-1)[k0:]
    err = err[~np.isnan(err)]
    kf = max(0, len(q) - 1 - int(round(FINAL_WINDOW_S / tick)))
    speed_mm = np.abs(rec.truth[kf:, :, 3] - rec.target[kf:, None, 3])
    head_mm = np.abs(wrap_array(rec.truth[kf:, :, 2] - rec.target[kf:, None, 2])) if N else np.zeros(1)
    vel = lambda a: a[..., 3:4] * np.stack([np.cos(a[..., 2]), np.sin(a[..., 2])], axis=-1)  # noqa: E731
    vel_mm = np.linalg.norm(vel(rec.truth[kf:]) - vel(rec.target[kf:, None]), axis=-1)
    stride = max(1, int(round(s.radio.period_s / tick)))
    linked = np.nan_to_num(rr[k0::stride], nan=np.inf) <= s.radio.range_m
    breaks = int((linked[:-1] & ~linked[1:]).sum()) if len(linked) > 1 else 0
    comps = [components(q[k], s.radio.range_m) for k in range(k0, len(q), stride)]
    energy = [deviation_energy(q[k], s.flocking.r_i_m, s.flocking.r_d_m) for k in range(k0, len(q), stride)]
    final_c = components(q[-1], s.radio.range_m)
    alive_final = int((~np.isnan(q[-1]).any(axis=1)).sum())
    rel = lambda c, n: (n - c) / (n - 1) if n > 1 else 1.0  # noqa: E731
    fin = lambda a: float(np.nanmin(a)) if np.isfinite(np.nan_to_num(a, nan=np.inf)).any() else math.inf  # noqa: E731
    out: dict[str, float | int | str] = {
        "collisions_robot_robot": contact_events(rr, contact_rr),
        "collisions_robot_target": contact_events(rt, contact_rt),
        "min_robot_distance_m": fin(rr),
        "min_target_distance_m": fin(rt),
        "min_simulator_distance_m": fin(ss),
        "max_tracking_error_m": float(err.max()) if err.size else math.nan,
        "rms_tracking_error_m": float(np.sqrt(np.mean(err**2))) if err.size else math.nan,
        "final_speed_mismatch_mps": float(np.nanmean(speed_mm)),
        "final_heading_mismatch_rad": float(np.nanmean(head_mm)),
        "final_velocity_mismatch_mps": float(np.nanmean(vel_mm)),
        "link_breaks": breaks,
        "final_components": final_c,
        "final_relative_connectivity": rel(final_c, alive_final),
        "min_relative_connectivity": float(min(rel(c, N) for c in comps)) if comps else math.nan,
        "final_deviation_energy": energy[-1] if energy else math.nan,
        "mean_deviation_energy": float(np.mean(energy)) if energy else math.nan,
        "robots_alive_at_end": alive_final,
        "trajectory_sha256": rec.sha256(),
    }
    if s.faults:
        k_over = max(f.start if f.kind in faults.INSTANT else min(f.end, len(q) - 1) for f in faults.schedule(s).faults)
        out["faults_over_s"] = k_over * tick
        out["flock_reformed_s"] = reform_time_s(
            [components(q[k], s.radio.range_m) for k in range(k_over, len(q), stride)], stride * tick
        )
    out.update(radio_summary(rec))
    out.update(estimation_summary(rec))
    plugins.load()
    for fn in _METRICS:
        out.update(fn(rec))
    return out


def radio_summary(rec: Record) -> dict[str, float | int]:
    st = list(rec.stats.values())
    keys = ("sent", "heard", "delivered", "dropped_range", "dropped_loss", "dropped_fault", "forgotten")
    tot = {k: sum(getattr(x, k) for x in st) for k in keys}
    hist: dict[int, int] = {}
    for x in st:
        for b, c in x.latency_hist_ms:
            hist[b] = hist.get(b, 0) + c
    out: dict[str, float | int] = {f"radio_{k}": v for k, v in tot.items()}
    if hist:
        bins = np.array(sorted(hist))
        cum = np.cumsum([hist[b] for b in bins])
        for p in (50, 90, 99):
            out[f"radio_latency_p{p}_ms"] = float(bins[np.searchsorted(cum, cum[-1] * p / 100.0)])
    return out
