"""Rerun views of the Chapter 3 agents (a kind's views, :func:`fleet.recording.views.register_view`).

Entities, besides the views every vehicle gets (``arena/robots`` draws an agent as a
triangle along its velocity, the radio views, the fleet's distances):

* ``arena/simulators``: the virtual ideal agents (3.8), as the robots' simulators are;
* ``arena/ideal_links``: the links of the ideal agents' proximity net (distance < r', Algorithm 2);
* ``arena/estimates``: every agent's estimate of the target (3.3), with its 2-sigma
  position ellipse in ``arena/estimates/ellipses`` (the covariance the agent propagates:
  consensus on the neighbours' covariances, then its local update);
* ``per_agent/tracking_error_m`` ||q_i - q_i^id|| (Theorem 2's rho), ``per_agent/estimate_error_m``
  ||q_hat_t^i - q_t||, ``per_agent/neighbours``, ``fleet/consensus_disagreement_m`` (mean
  distance of the position estimates from their mean).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from fleet.recording.style import palette
from fleet.recording.views import register_view
from fleet.scenario import Scenario
from fleet.wire import messages as m
from fleet.wire.agents import AgentTelemetry

KIND = "agent"
ELLIPSE_POINTS = 32
ELLIPSE_SIGMAS = 2.0
ESTIMATE_RADIUS_M = 0.12
LINK_RGB = (90, 170, 90)
SERIES = (
    ("per_agent/tracking_error_m", "||q - q_id||"),
    ("per_agent/estimate_error_m", "target estimate error"),
    ("per_agent/neighbours", "neighbours"),
)


def ellipse(cx: float, cy: float, pxx: float, pxy: float, pyy: float, sigmas: float = ELLIPSE_SIGMAS) -> np.ndarray:
    """The ``sigmas``-sigma contour of a 2-D Gaussian with covariance ``[[pxx, pxy], [pxy, pyy]]``
    centred at ``(cx, cy)``, as a closed line strip of :data:`ELLIPSE_POINTS` + 1 points."""
    vals, vecs = np.linalg.eigh(np.array([[pxx, pxy], [pxy, pyy]]))
    ang = np.linspace(0.0, 2.0 * math.pi, ELLIPSE_POINTS + 1)
    circle = np.stack([np.cos(ang), np.sin(ang)])
    return (vecs @ (sigmas * np.sqrt(np.maximum(vals, 0.0))[:, None] * circle)).T + (cx, cy)


class AgentViews:
    def __init__(self, rr: Any, rec: Any, s: Scenario):
        self.rr, self.rec, self.s = rr, rec, s
        self.n = s.run.robots
        self.colors = palette(self.n)
        self.r_i = s.flocking.r_i_m
        self.target: tuple[float, float] | None = None
        self.pos = np.full((self.n, 2), np.nan)

    def static(self) -> None:
        rr, rec, n = self.rr, self.rec, self.n
        rec.log("arena/estimates", rr.Points2D.from_fields(radii=ESTIMATE_RADIUS_M, colors=self.colors), static=True)
        rec.log("arena/estimates/ellipses", rr.LineStrips2D.from_fields(colors=self.colors, radii=0.02), static=True)
        rec.log("arena/ideal_links", rr.LineStrips2D.from_fields(colors=[LINK_RGB], radii=0.03), static=True)
        for ent, what in SERIES:
            rec.log(ent, rr.SeriesLines(names=[f"{what} agent {i}" for i in range(n)], colors=self.colors), static=True)
        rec.log("fleet/consensus_disagreement_m", rr.SeriesLines(names=["consensus disagreement"]), static=True)

    def tick(self, msgs: list[Any]) -> None:
        rr, rec, n = self.rr, self.rec, self.n
        tel: dict[int, AgentTelemetry] = {}
        for msg in msgs:
            if isinstance(msg, AgentTelemetry) and 0 <= msg.robot_id < n:
                tel[msg.robot_id] = msg
            elif isinstance(msg, m.Truth) and 0 <= msg.robot_id < n:
                self.pos[msg.robot_id] = (msg.x, msg.y)
            elif isinstance(msg, m.TargetState):
                self.target = (msg.x, msg.y)
        if not tel:
            return
        ids = sorted(tel)
        t = [tel[i] for i in ids]
        vid = np.array([(x.x_id, x.y_id) for x in t])
        est = np.array([(x.est_x, x.est_y) for x in t])
        rec.log("arena/simulators", rr.Points2D(vid))
        rec.log("arena/estimates", rr.Points2D(est, colors=self.colors[ids]))
        rec.log(
            "arena/estimates/ellipses",
            rr.LineStrips2D([ellipse(x.est_x, x.est_y, x.est_pxx, x.est_pxy, x.est_pyy) for x in t], colors=self.colors[ids]),
        )
        d = np.linalg.norm(vid[:, None] - vid[None], axis=-1)
        iu = np.triu_indices(len(ids), 1)
        near = d[iu] < self.r_i
        rec.log("arena/ideal_links", rr.LineStrips2D([[vid[a], vid[b]] for a, b in zip(iu[0][near], iu[1][near])]))
        track = np.full(n, np.nan)
        track[ids] = np.linalg.norm(self.pos[ids] - vid, axis=1)
        rec.log(SERIES[0][0], rr.Scalars(track))
        if self.target is not None:
            err = np.full(n, np.nan)
            err[ids] = np.linalg.norm(est - self.target, axis=1)
            rec.log(SERIES[1][0], rr.Scalars(err))
        nb = np.full(n, np.nan)
        nb[ids] = [x.neighbours for x in t]
        rec.log(SERIES[2][0], rr.Scalars(nb))
        rec.log("fleet/consensus_disagreement_m", rr.Scalars(float(np.mean(np.linalg.norm(est - est.mean(axis=0), axis=1)))))


def _factory(rr: Any, rec: Any, s: Scenario) -> AgentViews | None:
    return AgentViews(rr, rec, s) if s.run.vehicle == KIND else None


register_view(_factory)
