"""Rerun views of the Chapter 2 UAVs (a kind's views, :func:`fleet.recording.views.register_view`).

Entities, besides the views every vehicle gets (``arena/robots`` at the UAVs' true poses,
the trails, the radio views):

* ``arena/uavs``: each UAV as a triangle scaled to its orbit (a body radius is invisible
  at the scale of a 300 m orbit); ``arena/orbits``: each UAV's desired circle of radius
  rho_d around the target as its software sees it; ``arena/seen_target``: that target;
* ``per_uav/range_m``: rho (true) and rho_d; ``per_uav/eta_r_deg``: eta_r (true), the
  angle the laws drive to 0 (eta for a static target); ``per_uav/speed_mps``: V_g (it
  changes under (2.29));
* ``per_uav/target_speed_mps`` and ``per_uav/target_heading_deg``: the estimates (2.12)
  against the truth; ``per_uav/velocity_error_mps``: |omega_e - omega| against Theorem 1's
  bound (``mu``, ``d`` of the scenario's target, :func:`fleet.analysis.uavs.target_motion_bounds`);
* ``fleet/phase_difference_deg`` (cooperative runs): theta_{i+1} - theta_i of each link of
  the string and its desired value (2.32).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from fleet.analysis import uavs as ua
from fleet.control import uav_estimator as E
from fleet.control.unicycle import wrap_array
from fleet.recording.style import palette, register_tabs, triangles
from fleet.recording.views import register_view
from fleet.scenario import Scenario
from fleet.wire import messages as m
from fleet.wire.uavs import UAVTelemetry

KIND = "uav"
ORBIT_POINTS = 90
GLYPH_OF_ORBIT = 0.04  # a UAV's triangle: this fraction of its rho_d
TRUE_RGB = (20, 20, 20)


class UAVViews:
    def __init__(self, rr: Any, rec: Any, s: Scenario):
        self.rr, self.rec, self.s = rr, rec, s
        n = self.n = s.run.robots
        u = s.uavs
        self.colors = palette(n)
        self.rho_d = ua.per_uav(u.desired_ranges_m, n)
        self.coop = u.law == "cooperative" and n > 1
        self.pos = np.full((n, 3), np.nan)  # x, y, heading (from east)
        self.speed = np.full(n, np.nan)
        self.target: m.TargetState | None = None
        self.first: dict[int, tuple[float, float]] = {}  # UAV -> (first frame's time, |omega(t0)|)
        self.mu, self.d = ua.target_motion_bounds(s)

    def static(self) -> None:
        rr, rec, n, cols = self.rr, self.rec, self.n, self.colors
        rec.log("arena/uavs", rr.LineStrips2D.from_fields(colors=cols, radii=0.5), static=True)
        rec.log("arena/orbits", rr.LineStrips2D.from_fields(colors=cols, radii=0.3), static=True)
        rec.log("arena/seen_target", rr.Points2D.from_fields(colors=cols, radii=2.0), static=True)
        per = lambda what: [f"{what} uav {i}" for i in range(n)]  # noqa: E731
        two = np.r_[cols, cols]
        rec.log("per_uav/range_m", rr.SeriesLines(names=per("rho") + per("rho_d"), colors=two), static=True)
        rec.log("per_uav/eta_r_deg", rr.SeriesLines(names=per("eta_r"), colors=cols), static=True)
        rec.log("per_uav/speed_mps", rr.SeriesLines(names=per("V_g"), colors=cols), static=True)
        truth = np.r_[cols, np.array([TRUE_RGB], np.uint8)]
        rec.log("per_uav/target_speed_mps", rr.SeriesLines(names=per("V_t estimate") + ["V_t"], colors=truth), static=True)
        rec.log("per_uav/target_heading_deg", rr.SeriesLines(names=per("psi_t estimate") + ["psi_t"], colors=truth), static=True)
        rec.log(
            "per_uav/velocity_error_mps",
            rr.SeriesLines(names=per("|omega_e - omega|") + per("Theorem 1"), colors=two),
            static=True,
        )
        if self.coop:
            links = [f"theta_{i + 1} - theta_{i}" for i in range(n - 1)]
            rec.log(
                "fleet/phase_difference_deg",
                rr.SeriesLines(names=links + [f"{x} desired" for x in links], colors=np.r_[cols[1:], cols[1:]]),
                static=True,
            )

    def tick(self, msgs: list[Any]) -> None:
        rr, rec, n = self.rr, self.rec, self.n
        tel: dict[int, UAVTelemetry] = {}
        for msg in msgs:
            if isinstance(msg, UAVTelemetry) and 0 <= msg.robot_id < n:
                tel[msg.robot_id] = msg
            elif isinstance(msg, m.Truth) and 0 <= msg.robot_id < n:
                self.pos[msg.robot_id] = (msg.x, msg.y, msg.theta)
                self.speed[msg.robot_id] = msg.v
            elif isinstance(msg, m.TargetState):
                self.target = msg
        tg = self.target
        if not tel or tg is None:
            return
        rec.log("arena/uavs", rr.LineStrips2D(triangles(self.pos, GLYPH_OF_ORBIT * float(np.max(self.rho_d)))))
        ids = sorted(tel)
        ang = np.linspace(0.0, 2 * math.pi, ORBIT_POINTS + 1)
        circle = np.stack([np.cos(ang), np.sin(ang)], axis=-1)
        seen = np.array([(tel[i].target_x, tel[i].target_y) for i in ids])
        rec.log("arena/orbits", rr.LineStrips2D([c + self.rho_d[i] * circle for i, c in zip(ids, seen)], colors=self.colors[ids]))
        rec.log("arena/seen_target", rr.Points2D(seen, colors=self.colors[ids]))
        d = np.array([tg.x, tg.y]) - self.pos[:, :2]
        rho = np.hypot(d[:, 0], d[:, 1])
        theta = np.arctan2(d[:, 0], d[:, 1])
        vt = np.array([tg.v * math.cos(tg.theta), tg.v * math.sin(tg.theta)])
        rv = self.speed[:, None] * np.stack([np.cos(self.pos[:, 2]), np.sin(self.pos[:, 2])], axis=-1) - vt
        eta_r = wrap_array(np.arctan2(rv[:, 0], rv[:, 1]) - theta + 0.5 * math.pi)
        rec.log("per_uav/range_m", rr.Scalars(np.r_[rho, self.rho_d]))
        rec.log("per_uav/eta_r_deg", rr.Scalars(np.degrees(eta_r)))
        rec.log("per_uav/speed_mps", rr.Scalars(self.speed))
        est = np.full((n, 2), np.nan)
        for i in ids:
            if tel[i].est_t_s >= 0:
                est[i] = (tel[i].omega_e_x, tel[i].omega_e_y)
                self.first.setdefault(i, (tel[i].est_t_s, float(np.hypot(*vt))))
        psi_t = math.degrees(math.atan2(vt[0], vt[1])) if tg.v > 0 else np.nan
        rec.log("per_uav/target_speed_mps", rr.Scalars(np.r_[np.hypot(est[:, 0], est[:, 1]), tg.v]))
        rec.log("per_uav/target_heading_deg", rr.Scalars(np.r_[np.degrees(np.arctan2(est[:, 0], est[:, 1])), psi_t]))
        bound = np.full(n, np.nan)
        p = self.s.uavs.estimator
        for i, (t0, w0) in self.first.items():
            if i in tel and math.isfinite(self.d):
                bound[i] = float(E.estimation_error_bound(tel[i].est_t_s - t0, p, self.mu, self.d, w0))
        rec.log("per_uav/velocity_error_mps", rr.Scalars(np.r_[np.hypot(est[:, 0] - vt[0], est[:, 1] - vt[1]), bound]))
        if self.coop:
            ph = np.radians(np.array(self.s.uavs.phases_deg, dtype=float))
            diff = np.degrees(wrap_array(theta[1:] - theta[:-1]))
            rec.log("fleet/phase_difference_deg", rr.Scalars(np.r_[diff, np.degrees(wrap_array(ph[1:] - ph[:-1]))]))


def _factory(rr: Any, rec: Any, s: Scenario) -> UAVViews | None:
    return UAVViews(rr, rec, s) if s.run.vehicle == KIND else None


def _tabs(s: Scenario) -> list[tuple[str, list[str]]]:
    if s.run.vehicle != KIND:
        return []
    tabs = [
        ("Range rho, rho_d [m]", ["per_uav/range_m"]),
        ("eta_r [deg]", ["per_uav/eta_r_deg"]),
        ("Ground speed V_g [m/s]", ["per_uav/speed_mps"]),
        ("Target speed: estimates and truth [m/s]", ["per_uav/target_speed_mps"]),
        ("Target heading: estimates and truth [deg]", ["per_uav/target_heading_deg"]),
        ("|omega_e - omega| and Theorem 1 [m/s]", ["per_uav/velocity_error_mps"]),
    ]
    if s.uavs.law == "cooperative" and s.run.robots > 1:
        tabs.insert(0, ("Phase differences [deg]", ["fleet/phase_difference_deg"]))
    return tabs


register_view(_factory)
register_tabs("UAVs", _tabs)
