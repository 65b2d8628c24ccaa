"""The fleet as the recorder last saw it: :class:`FleetFrame` holds, at the current tick,
every robot's true pose and speeds, its simulator's pose and its telemetry, the target, the
recent trail, the newest radio counters of every robot, the pairs in contact and the camera
switch state; :meth:`FleetFrame.update` applies one tick's messages and returns what else
they brought (:class:`TickNews`: simulator states, impairments, pose fixes, camera switches,
robots that stopped or came back). Pure numpy, no Rerun: the views
(:mod:`fleet.recording.views`) draw the frame, the sink (:mod:`fleet.recording.sink`) drives
both.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.spatial.distance import pdist

from fleet.analysis.record import newest_stats
from fleet.scenario import Scenario
from fleet.wire import messages as m

TRAIL_S = 10.0  # how much of every robot's path the trail keeps
TELEMETRY_COLUMNS = 9  # v_s, w_s, v_c, w_c, sigma_v, sigma_w, neighbours heard, stale, forgotten

Pair = tuple[int, int]  # (robot, robot), or (robot, -1) for a robot and the target


@dataclass
class TickNews:
    """What one tick's messages brought besides the state they updated in the frame."""

    seen: np.ndarray  # bool (n,): robots whose truth arrived this tick
    telemetry: bool = False  # some robot's telemetry arrived
    radio_stats: bool = False  # some RadioStats arrived
    sims: list[m.SimState] = field(default_factory=list)
    impairs: list[m.Impair] = field(default_factory=list)
    fixes: list[tuple[int, float, float]] = field(default_factory=list)  # (robot id, x, y) of each pose fix
    cameras: list[tuple[int, bool]] = field(default_factory=list)  # (on mask, service on) at each switch
    changed: list[int] = field(default_factory=list)  # robots that stopped or came back (if any truth came)
    receivers: dict[int, tuple[float, float]] = field(default_factory=dict)  # seen robot -> true (x, y)


def _is_camera_status(msg: Any) -> bool:
    """The positioning service's status (a plug-in's message type: known by its fields)."""
    return hasattr(msg, "on_mask") and hasattr(msg, "service_on")


class FleetFrame:
    """The fleet's state at the current tick, updated from each tick's messages."""

    def __init__(self, s: Scenario):
        n = self.n = s.run.robots
        self.body_radius_m = s.arena.body_radius_m
        self.target_radius_m = s.target.body_radius_m
        self.q = np.zeros((n, 3))  # last true pose of every robot
        self.v = np.zeros((n, 2))  # last (v, w)
        self.qs = np.zeros((n, 3))  # last simulator pose
        self.telem = np.full((n, TELEMETRY_COLUMNS), np.nan)  # see TELEMETRY_COLUMNS
        self.target = np.zeros(4)  # x, y, theta, v
        self.alive = np.ones(n, bool)  # robots whose truth arrived in the last tick that had any
        # one position per radio period (keep_trail), TRAIL_S long, at least a segment
        self.trail: deque[np.ndarray] = deque(maxlen=max(2, int(round(TRAIL_S / s.radio.period_s)) + 1))
        self.stats: dict[int, m.RadioStats] = {}  # newest radio counters of every robot
        self.contacts: set[Pair] = set()  # pairs in contact at the last proximity()
        self.camera_mask: int | None = None  # cameras on at the last status (0: service down)
        self._pairs = np.triu_indices(n, 1)  # pdist order

    def start(self, poses: np.ndarray, init: list[Any]) -> None:
        """The state before the first tick: the initial poses and the initial inbox's target."""
        self.q[:] = poses
        self.qs[:] = poses
        for msg in init:
            if isinstance(msg, m.TargetState):
                self.target[:] = (msg.x, msg.y, msg.theta, msg.v)

    def update(self, msgs: list[Any]) -> TickNews:
        """Apply the messages of one tick; the rest of what they say is returned."""
        n = self.n
        news = TickNews(seen=np.zeros(n, bool))
        for msg in msgs:
            if isinstance(msg, m.Truth):
                i = msg.robot_id
                if 0 <= i < n:
                    self.q[i] = (msg.x, msg.y, msg.theta)
                    self.v[i] = (msg.v, msg.w)
                    news.seen[i] = True
            elif isinstance(msg, m.Telemetry):
                i = msg.robot_id
                if 0 <= i < n:
                    self.qs[i] = (msg.sim_x, msg.sim_y, msg.sim_theta)
                    self.telem[i] = (
                        msg.v_s,
                        msg.w_s,
                        msg.v_c,
                        msg.w_c,
                        msg.sigma_v,
                        msg.sigma_w,
                        msg.neighbours,
                        msg.stale_neighbours,
                        msg.forgotten_neighbours,
                    )
                    news.telemetry = True
            elif isinstance(msg, m.TargetState):
                self.target[:] = (msg.x, msg.y, msg.theta, msg.v)
            elif isinstance(msg, m.SimState):
                news.sims.append(msg)
            elif isinstance(msg, m.RadioStats):
                news.radio_stats = True
                if 0 <= msg.robot_id < n:
                    self.stats[msg.robot_id] = newest_stats(self.stats.get(msg.robot_id), msg)
            elif isinstance(msg, m.Impair):
                news.impairs.append(msg)
            elif isinstance(msg, m.PoseFix):
                news.fixes.append((msg.robot_id, msg.x, msg.y))
            elif _is_camera_status(msg):
                mask = int(msg.on_mask) if msg.service_on else 0
                if mask != self.camera_mask:
                    news.cameras.append((mask, bool(msg.service_on)))
                    self.camera_mask = mask
        if news.seen.any():
            news.changed = [int(i) for i in np.flatnonzero(news.seen != self.alive)]
            self.alive = news.seen
        news.receivers = {int(i): (float(self.q[i, 0]), float(self.q[i, 1])) for i in np.flatnonzero(news.seen)}
        return news

    def proximity(self) -> tuple[list[float], set[Pair], list[Pair]]:
        """Min distances (robot-robot, robot-target, simulator-simulator; inf without a pair),
        the pairs in physical contact (robots closer than two body radii, a robot and the
        target closer than the sum of their radii) and those not in contact at the last call."""
        xy, sxy = self.q[:, :2], self.qs[:, :2]
        r_b = self.body_radius_m
        d_rt = np.hypot(xy[:, 0] - self.target[0], xy[:, 1] - self.target[1])
        if self.n > 1:
            d_rr, d_ss = pdist(xy), pdist(sxy)
            mins = [float(d_rr.min()), float(d_rt.min()), float(d_ss.min())]
            ii, jj = self._pairs
            close = np.flatnonzero(d_rr < 2 * r_b)
            pairs = {(int(ii[c]), int(jj[c])) for c in close}
        else:
            mins, pairs = [math.inf, float(d_rt.min()), math.inf], set()
        pairs |= {(int(i), -1) for i in np.flatnonzero(d_rt < r_b + self.target_radius_m)}
        new = sorted(pairs - self.contacts)
        self.contacts = pairs
        return mins, pairs, new

    def keep_trail(self) -> None:
        """Add every robot's position to the trail (once a radio period)."""
        self.trail.append(self.q[:, :2].copy())
