"""Thesis-style figures of a run (PNG, matplotlib's Agg canvas, no display needed).

Drawn from a recording read back by :mod:`fleet.recording.readback`:

* ``trajectories.png`` robots (solid), their simulators (dashed) and the target (thick
  black), start circles and end triangles along the heading (cf. Fig. 4.6);
* ``velocities.png`` speed, turn rate and heading of every robot and of the target
  against time (cf. Fig. 4.7);
* ``snapshots.png`` the fleet at a few instants with the radio links delivered in the
  nearest radio period (cf. Fig. 4.8);
* ``distances.png`` minimum robot-robot, robot-target and simulator-simulator distances
  against time with the contact distance and r_c;
* ``tracking_error.png`` ||q_i - q_s^i|| of every robot against time (and the maximum);
* ``l1_estimates.png`` the L1 estimates sigma_hat_v, sigma_hat_w (L1 inner loops only);
* Chapter 3 agents: ``agent_velocities.png``, ``target_estimates.png``;
* Chapter 2 UAVs: ``uav_range_eta.png`` rho and eta_r of every UAV (cf. Figs 2.3b-2.6b),
  ``uav_estimates.png`` the target's speed and heading estimates (2.12) against the truth
  and the estimation error against Theorem 1's bound, ``uav_phases.png`` the phase
  differences of a cooperative run (cf. Fig 2.8b).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.distance import pdist

from fleet.analysis import uavs
from fleet.analysis.record import Record
from fleet.recording.readback import Recording

STYLE = {
    "font.family": "serif",
    "font.size": 9,
    "axes.titlesize": 10,
    "axes.labelsize": 9,
    "legend.fontsize": 7,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "lines.linewidth": 0.9,
    "savefig.dpi": 150,
    "savefig.bbox": "tight",
}


def _figure(w_in: float, h_in: float) -> Any:
    # matplotlib is imported only when a figure is drawn (a run never needs it)
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(w_in, h_in))
    FigureCanvasAgg(fig)
    return fig


def _colors(n: int) -> list[Any]:
    from matplotlib import colormaps  # deferred like every matplotlib import here

    cmap = colormaps["tab20" if n > 10 else "tab10"]
    return [cmap(i % cmap.N) for i in range(n)]


def _marker(ax: Any, x: float, y: float, th: float, size: float, color: Any) -> None:
    """An oriented triangle at a pose (nose along the heading)."""
    ang = np.array([th, th + 2.5, th - 2.5])
    rad = np.array([1.6, 1.0, 1.0]) * size
    ax.fill(x + rad * np.cos(ang), y + rad * np.sin(ang), color=color, lw=0.4, ec="k", zorder=4)


def _time(rec: Record) -> np.ndarray:
    return np.arange(rec.truth.shape[0]) * rec.s.run.tick_s


def trajectories(rec: Record, path: Path) -> Path:
    s, n = rec.s, rec.truth.shape[1]
    fig = _figure(6.0, 5.0)
    ax = fig.add_subplot()
    cols = _colors(n)
    r_b = s.arena.body_radius_m
    for i in range(n):
        q, qs = rec.truth[:, i], rec.sim[:, i]
        ax.plot(q[:, 0], q[:, 1], "-", color=cols[i], lw=0.9)
        ax.plot(qs[:, 0], qs[:, 1], "--", color=cols[i], lw=0.6, alpha=0.8)
        ax.plot(q[0, 0], q[0, 1], "o", mfc="none", mec=cols[i], ms=4)
        last = np.flatnonzero(~np.isnan(q[:, 0]))
        if last.size:
            j = last[-1]
            _marker(ax, q[j, 0], q[j, 1], q[j, 2], 1.4 * r_b, cols[i])
    tg = rec.target
    ax.plot(tg[:, 0], tg[:, 1], "-", color="k", lw=2.0, label="target")
    ax.plot(tg[-1, 0], tg[-1, 1], "*", color="k", ms=10)
    ax.plot([], [], "-", color="0.4", label="robots")
    ax.plot([], [], "--", color="0.4", label="simulators")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"{s.name or 'run'}: trajectories of {n} robots, their simulators and the target")
    ax.legend(loc="best")
    fig.savefig(path)
    return path


def velocities(rec: Record, path: Path) -> Path:
    n = rec.truth.shape[1]
    t = _time(rec)
    cols = _colors(n)
    fig = _figure(6.5, 6.5)
    axs = fig.subplots(3, 1, sharex=True)
    tgt_th = rec.target[:, 2]
    for i in range(n):
        axs[0].plot(t, rec.truth[:, i, 3], color=cols[i], lw=0.6)
        axs[1].plot(t, rec.truth[:, i, 4], color=cols[i], lw=0.6)
        rel = np.unwrap(np.nan_to_num(rec.truth[:, i, 2] - tgt_th))  # continuous, ends near the target's
        rel -= 2 * np.pi * np.round(rel[-1] / (2 * np.pi))
        axs[2].plot(t, tgt_th + rel, color=cols[i], lw=0.6)
    axs[0].plot(t, rec.target[:, 3], "k--", lw=1.6, label="target")
    axs[2].plot(t, tgt_th, "k--", lw=1.6, label="target")
    axs[0].set_ylabel("speed v [m/s]")
    axs[1].set_ylabel("turn rate w [rad/s]")
    axs[2].set_ylabel("heading theta [rad]")
    axs[2].set_xlabel("time [s]")
    axs[0].legend(loc="best")
    axs[0].set_title("velocities, turn rates and headings of the robots")
    fig.align_ylabels(axs)
    fig.savefig(path)
    return path


def _links_at(r: Recording | None, rec: Record, k: int) -> np.ndarray:
    """Delivered (src, dst) pairs of the radio period nearest tick k (without a record: the range graph)."""
    if r is not None and r.links:
        return r.links[min(r.links, key=lambda x: (abs(x - k), x))]
    q = rec.truth[k, :, :2]
    ok = ~np.isnan(q).any(axis=1)
    idx = np.flatnonzero(ok)
    if idx.size < 2:
        return np.zeros((0, 2), int)
    pairs = cKDTree(q[idx]).query_pairs(rec.s.radio.range_m, output_type="ndarray")
    return idx[pairs]


def snapshots(rec: Record, path: Path, times_s: Sequence[float] | None = None, r: Recording | None = None) -> Path:
    s, n = rec.s, rec.truth.shape[1]
    T = rec.truth.shape[0] - 1
    dur = T * s.run.tick_s
    times = list(times_s) if times_s else [0.0, dur / 3, 2 * dur / 3, dur]
    ks = [min(T, max(0, int(round(t / s.run.tick_s)))) for t in times]
    cols = _colors(n)
    cn = min(len(ks), 4)
    rows = math.ceil(len(ks) / cn)
    fig = _figure(3.2 * cn, 3.2 * rows)
    axs = np.atleast_1d(fig.subplots(rows, cn, squeeze=False)).ravel()
    r_b = s.arena.body_radius_m
    for ax, k in zip(axs, ks):
        q = rec.truth[k]
        for a, b in _links_at(r, rec, k):
            if not (np.isnan(q[a]).any() or np.isnan(q[b]).any()):
                ax.plot([q[a, 0], q[b, 0]], [q[a, 1], q[b, 1]], "-", color="0.55", lw=0.5, zorder=1)
        for i in range(n):
            if not np.isnan(q[i]).any():
                _marker(ax, q[i, 0], q[i, 1], q[i, 2], 1.6 * r_b, cols[i])
                ax.plot(rec.sim[k, i, 0], rec.sim[k, i, 1], ".", color=cols[i], ms=2, zorder=3)
        ax.plot(rec.target[k, 0], rec.target[k, 1], "*", color="k", ms=9, zorder=5)
        lo = min(np.nanmin(q[:, 0]), rec.target[k, 0]), min(np.nanmin(q[:, 1]), rec.target[k, 1])
        hi = max(np.nanmax(q[:, 0]), rec.target[k, 0]), max(np.nanmax(q[:, 1]), rec.target[k, 1])
        c = ((lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2)
        half = max(hi[0] - lo[0], hi[1] - lo[1]) / 2 + 1.5
        ax.set_xlim(c[0] - half, c[0] + half)
        ax.set_ylim(c[1] - half, c[1] + half)
        ax.set_aspect("equal")
        ax.set_title(f"t = {k * s.run.tick_s:g} s")
        ax.set_xlabel("x [m]")
    for ax in axs[len(ks) :]:
        ax.set_visible(False)
    axs[0].set_ylabel("y [m]")
    fig.suptitle("snapshots with the radio links delivered in the nearest radio period")
    fig.savefig(path)
    return path


def _pairwise_min(q: np.ndarray) -> np.ndarray:
    if q.shape[1] < 2:
        return np.full(len(q), np.nan)
    return np.array([np.nanmin(pdist(x)) if not np.isnan(x).all() else np.nan for x in q])


def distances(rec: Record, path: Path) -> Path:
    s = rec.s
    t = _time(rec)
    q, qs = rec.truth[:, :, :2], rec.sim[:, :, :2]
    d_rt = np.nanmin(np.linalg.norm(q - rec.target[:, None, :2], axis=-1), axis=1)
    fig = _figure(6.5, 3.2)
    ax = fig.add_subplot()
    ax.plot(t, _pairwise_min(q), color="tab:red", label="robot-robot")
    ax.plot(t, d_rt, color="tab:blue", label="robot-target")
    ax.plot(t, _pairwise_min(qs), color="tab:green", lw=0.7, label="simulator-simulator")
    ax.axhline(2 * s.arena.body_radius_m, color="k", ls=":", lw=0.8, label="contact (2 body radius)")
    ax.axhline(s.flocking.r_c_m, color="tab:red", ls="--", lw=0.7, label="r_c")
    ax.axhline(s.flocking.R_c_m, color="tab:blue", ls="--", lw=0.7, label="R_c")
    ax.set_ylim(bottom=0)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("minimum distance [m]")
    ax.set_title("minimum distances")
    ax.legend(loc="lower right", ncols=3)
    fig.savefig(path)
    return path


def tracking_error(rec: Record, path: Path) -> Path:
    n = rec.truth.shape[1]
    t = _time(rec)
    err = np.linalg.norm(rec.truth[:, :, :2] - rec.sim[:, :, :2], axis=-1)
    cols = _colors(n)
    fig = _figure(6.5, 3.2)
    ax = fig.add_subplot()
    for i in range(n):
        ax.plot(t, err[:, i], color=cols[i], lw=0.5, alpha=0.8)
    ax.plot(t, np.nanmax(err, axis=1), "k", lw=1.2, label="max over robots")
    ax.axhline(rec.s.design.d_e_m, color="0.4", ls="--", lw=0.8, label="declared bound d_e")
    ax.set_ylim(bottom=0)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("||q - q_s|| [m]")
    ax.set_title("tracking error of every robot against its simulator")
    ax.legend(loc="best")
    fig.savefig(path)
    return path


def l1_estimates(rec: Record, path: Path) -> Path:
    n = rec.truth.shape[1]
    t = _time(rec)
    cols = _colors(n)
    fig = _figure(6.5, 4.5)
    axs = fig.subplots(2, 1, sharex=True)
    for i in range(n):
        axs[0].plot(t, rec.cmd[:, i, 2], color=cols[i], lw=0.5)
        axs[1].plot(t, rec.cmd[:, i, 3], color=cols[i], lw=0.5)
    axs[0].set_ylabel("sigma_hat_v")
    axs[1].set_ylabel("sigma_hat_w")
    axs[1].set_xlabel("time [s]")
    axs[0].set_title("L1 adaptive estimates")
    fig.savefig(path)
    return path


def agent_velocities(rec: Record, path: Path) -> Path:
    """Figs 3.4, 3.6, 3.7: the agents' velocity components against the target's."""
    n, t = rec.truth.shape[1], _time(rec)
    cols = _colors(n)
    fig = _figure(6.5, 5.0)
    axs = fig.subplots(2, 1, sharex=True)
    for ax, f, name in ((axs[0], np.cos, "x"), (axs[1], np.sin, "y")):
        for i in range(n):
            ax.plot(t, rec.truth[:, i, 3] * f(rec.truth[:, i, 2]), color=cols[i], lw=0.7)
        ax.plot(t, rec.target[:, 3] * f(rec.target[:, 2]), "k--", lw=1.6, label="target")
        ax.set_ylabel(f"velocity {name} [m/s]")
    axs[1].set_xlabel("time [s]")
    axs[0].legend(loc="best")
    axs[0].set_title("velocities of the agents")
    fig.align_ylabels(axs)
    fig.savefig(path)
    return path


def target_estimates(rec: Record, path: Path) -> Path:
    """Every agent's error in its estimate of the target's position (3.3); blind agents dashed."""
    est, meas = rec.extra["target_estimate"], rec.extra["measuring"][..., 0]
    n, t = est.shape[1], _time(rec)
    cols = _colors(n)
    fig = _figure(6.5, 3.5)
    ax = fig.add_subplot(1, 1, 1)
    err = np.linalg.norm(est[..., :2] - rec.target[:, None, :2], axis=-1)
    for i in range(n):
        blind = not np.nanmax(np.nan_to_num(meas[:, i], nan=0.0)) > 0.5
        ax.semilogy(t, err[:, i], "--" if blind else "-", color=cols[i], lw=0.8, label=f"agent {i}{' (blind)' if blind else ''}")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("|estimate - target| [m]")
    ax.set_title("distributed estimation of the target (3.3)")
    ax.legend(loc="best", fontsize="x-small", ncol=2)
    fig.savefig(path)
    return path


def uav_range_eta(rec: Record, path: Path) -> Path:
    """Figs 2.3b-2.6b: rho (desired dashed) and eta_r of every UAV."""
    g, n, t = uavs.geometry(rec), rec.truth.shape[1], _time(rec)
    rho_d = uavs.per_uav(rec.s.uavs.desired_ranges_m, n)
    cols = _colors(n)
    fig = _figure(6.5, 5.0)
    axs = fig.subplots(2, 1, sharex=True)
    for i in range(n):
        axs[0].plot(t, g["rho"][:, i], color=cols[i], label=f"UAV {i}")
        axs[0].axhline(rho_d[i], color=cols[i], ls="--", lw=0.7)
        axs[1].plot(t, np.degrees(g["eta_r"][:, i]), color=cols[i])
    axs[0].set_ylabel("rho [m]")
    axs[1].set_ylabel("eta_r [deg]")
    axs[1].set_xlabel("time [s]")
    axs[0].legend(loc="best")
    axs[0].set_title(f"range and relative angle ({rec.s.uavs.law} law, {rec.s.uavs.feedback} fed)")
    fig.align_ylabels(axs)
    fig.savefig(path)
    return path


def uav_estimates(rec: Record, path: Path) -> Path:
    """The estimator (2.8)-(2.12) of every UAV: V_t and psi_t estimates against the truth,
    |omega_e - omega| against Theorem 1's bound (log scale)."""
    n = rec.truth.shape[1]
    cols = _colors(n)
    w = uavs.target_velocity(rec)
    t = _time(rec)
    fig = _figure(6.5, 6.5)
    axs = fig.subplots(3, 1, sharex=True)
    axs[0].plot(t, np.hypot(w[:, 0], w[:, 1]), "k--", lw=1.4, label="target")
    axs[1].plot(t, np.degrees(np.arctan2(w[:, 0], w[:, 1])), "k--", lw=1.4)
    for i in range(n):
        got = uavs.estimate_errors(rec, i)
        if got is None:
            continue
        t_c, err, we = got
        axs[0].plot(t_c, np.hypot(we[:, 0], we[:, 1]), color=cols[i], label=f"UAV {i}")
        axs[1].plot(t_c, np.degrees(np.arctan2(we[:, 0], we[:, 1])), color=cols[i])
        axs[2].semilogy(t_c, np.maximum(err, 1e-6), color=cols[i])
        axs[2].semilogy(t_c, uavs.theorem1_bound(rec, t_c), color=cols[i], ls="--", lw=0.7)
    axs[0].set_ylabel("V_t [m/s]")
    axs[1].set_ylabel("psi_t [deg]")
    axs[2].set_ylabel("|omega_e - omega| [m/s]")
    axs[2].set_xlabel("time [s]")
    axs[0].legend(loc="best")
    axs[0].set_title("target velocity estimates (2.12); Theorem 1's bound dashed")
    fig.align_ylabels(axs)
    fig.savefig(path)
    return path


def uav_phases(rec: Record, path: Path) -> Path:
    """Fig 2.8b: theta_{i+1} - theta_i of each link of the string against its desired value."""
    pe = uavs.phase_errors_deg(rec, uavs.geometry(rec)["theta"])
    ph = np.array(rec.s.uavs.phases_deg, dtype=float)
    t, n = _time(rec), pe.shape[1] + 1
    cols = _colors(n)
    fig = _figure(6.5, 3.5)
    ax = fig.add_subplot(1, 1, 1)
    for i in range(n - 1):
        want = float(np.degrees(np.angle(np.exp(1j * np.radians(ph[i + 1] - ph[i])))))
        ax.plot(t, pe[:, i] + want, color=cols[i + 1], label=f"theta_{i + 1} - theta_{i}")
        ax.axhline(want, color=cols[i + 1], ls="--", lw=0.7)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("phase difference [deg]")
    ax.set_title("cooperative tracking (2.32)")
    ax.legend(loc="best")
    fig.savefig(path)
    return path


def render(r: Recording, out_dir: str | Path, snapshot_times_s: Sequence[float] | None = None) -> list[Path]:
    """Write every figure of a run into ``out_dir``; return the paths."""
    import matplotlib  # deferred: see _figure

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rec = r.record if r.complete else r.trimmed()
    with matplotlib.rc_context(STYLE):
        paths = [
            trajectories(rec, out / "trajectories.png"),
            velocities(rec, out / "velocities.png"),
            snapshots(rec, out / "snapshots.png", snapshot_times_s, r),
            distances(rec, out / "distances.png"),
            tracking_error(rec, out / "tracking_error.png"),
        ]
        if rec.s.run.vehicle == "robot" and rec.s.inner.kind == "l1":
            paths.append(l1_estimates(rec, out / "l1_estimates.png"))
        if "target_estimate" in rec.extra:  # the Chapter 3 agents
            paths.append(agent_velocities(rec, out / "agent_velocities.png"))
            if rec.s.agents.estimate:
                paths.append(target_estimates(rec, out / "target_estimates.png"))
        if "uav_estimate" in rec.extra:  # the Chapter 2 UAVs
            paths.append(uav_range_eta(rec, out / "uav_range_eta.png"))
            if np.isfinite(rec.extra["uav_estimate"][..., 0]).any():  # the camera was on
                paths.append(uav_estimates(rec, out / "uav_estimates.png"))
            if rec.s.uavs.law == "cooperative" and rec.s.run.robots > 1:
                paths.append(uav_phases(rec, out / "uav_phases.png"))
    return paths


def sweep_plot(rows: Sequence[dict[str, Any]], path: Path, metric: str, x: str, by: str | None = None) -> Path:
    """A sweep (``results.json`` rows): ``metric`` against parameter ``x``, one line per value
    of parameter ``by``; each point the mean over the seeds, the bar from the best to the worst."""
    groups: dict[Any, dict[Any, list[float]]] = {}
    for r in rows:
        v = r["summary"].get(metric)
        if not isinstance(v, (int, float)) or isinstance(v, bool) or v != v:
            continue
        key = r["params"].get(by) if by else None
        groups.setdefault(key, {}).setdefault(r["params"][x], []).append(float(v))
    fig = _figure(6.0, 4.0)
    ax = fig.add_subplot(1, 1, 1)
    for color, (key, pts) in zip(_colors(max(1, len(groups))), groups.items()):
        xs = list(pts)
        numeric = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in xs)
        pos = xs if numeric else list(range(len(xs)))
        mean = [float(np.mean(pts[v])) for v in xs]
        lo = [m - min(pts[v]) for m, v in zip(mean, xs)]
        hi = [max(pts[v]) - m for m, v in zip(mean, xs)]
        ax.errorbar(pos, mean, yerr=[lo, hi], marker="o", capsize=3, color=color, label=f"{by} = {key}" if by else None)
        if not numeric:
            ax.set_xticks(pos, [str(v) for v in xs])
    ax.set_xlabel(x)
    ax.set_ylabel(metric)
    if by:
        ax.legend()
    ax.grid(alpha=0.3)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    return path
