"""The positioning service as a node: ceiling cameras plus their fusion center.

Each tick ``k`` the node hears every robot's ground truth at ``t_k`` (an emulation topic)
and takes the frames its cameras capture in ``(t_{k-1}, t_k]``: a vehicle's pose at a
capture time between two truth samples is interpolated (linear in position and in the
wrapped heading; below 0.2 mm at the testbed's speeds and a 20 Hz tick). A camera that
is on detects each vehicle in its tile with its detection probability, sees it through
its own calibration error, adds the position and heading noise of that spot of the image
(:mod:`positioning.cameras`) and, rarely, reads another vehicle's marker. The detection reaches the fusion center
``latency_s`` after capture. At ``rate_hz`` the fusion center merges, per vehicle, the
newest detections of overlapping cameras (:func:`positioning.fusion.fuse`) and sends each
vehicle seen since its previous broadcast its fix (:class:`fleet.wire.messages.PoseFix`) on
that vehicle's own key, stamped with its capture time: a robot decodes its own fixes only.
What the node returns from tick ``k`` arrives at ``t_{k+1}``; a detection is broadcast
at the first tick it is ready by then, so the end-to-end delay is quantised to ticks.

Faults: scheduled camera switches (``events``, and the scenario's ``camera-off`` faults,
:mod:`fleet.scenario.faults`) act from their time on, frame by frame;
live :class:`positioning.messages.CameraCommand` messages from the tick ``k`` they arrive
(the frames captured in ``(t_{k-1}, t_k]`` on);
during a service outage (``outages_s``, and the ``positioning-off`` faults) no frame is taken, pending detections are lost and nothing is
broadcast.

All randomness comes from one generator per camera seeded from the run seed, drawn in
frame order and in robot-id order within a frame, so the node is a pure function of its
inbox sequence.
"""

from __future__ import annotations

import math

from fleet.control.unicycle import arc, wrap
from fleet.scenario import Scenario, faults
from fleet.sim import streams
from fleet.wire import keys
from fleet.wire import messages as m
from fleet.wire.messages import PoseFix
from positioning.cameras import Camera, calibrations, layout
from positioning.fusion import Detection, fuse
from positioning.messages import CameraCommand, CameraStatus, PositioningStats
from positioning.spec import CameraEventSpec

EPS_S = 1e-9
GATE = 5.0  # standard deviations two detections of one marker may differ by


class PositioningNode:
    kind = "positioning"
    name = "positioning"
    subscriptions = (keys.ROBOT_TRUTH, keys.CAMERA_CONTROL, keys.FAULT)

    def __init__(self, s: Scenario, seed: int = 0):
        self.s = s
        p = s.positioning
        self.tick_s = s.run.tick_s
        self.cams: tuple[Camera, ...] = layout(p)
        self.rngs = [streams.camera_noise(seed, c.id) for c in self.cams]
        self.calib = calibrations(p, seed)
        self.next_frame = [0] * len(self.cams)
        self.on = [True] * len(self.cams)
        sched = faults.schedule(s)
        off = [(f.start * self.tick_s, f.end * self.tick_s, f.camera) for f in sched.windows("camera-off")]
        fault_events = [CameraEventSpec(a, cam, False) for a, _, cam in off] + [
            CameraEventSpec(b, cam, True) for _, b, cam in off
        ]
        self.events = sorted((*p.events, *fault_events), key=lambda e: e.t_s)
        self.next_event = 0
        down = [(f.start * self.tick_s, f.end * self.tick_s) for f in sched.windows("positioning-off")]
        self.outages = tuple(sorted((*p.outages_s, *down)))
        self.every = max(1, int(round(1.0 / (p.rate_hz * self.tick_s))))
        self.sync_tol = p.sync_tolerance_s
        self.feather_m = p.feather * p.overlap_m
        # how far two cameras may disagree on one marker through their calibration errors
        reach = max((0.0 if c.is_global else math.hypot(c.half_w_m, c.half_h_m)) for c in self.cams)
        self.tolerance_m = GATE * math.sqrt(2.0) * (p.camera.calibration_m + p.camera.calibration_rad * reach)
        self.prev: dict[int, m.Truth] = {}
        self.pending: list[Detection] = []
        self.last_xy: dict[int, tuple[float, float]] = {}
        self.status: tuple[int, bool] | None = None
        self.counts = dict(frames=0, detections=0, missed=0, mixups=0, conflicts=0, broadcasts=0, poses_sent=0)

    # ------------------------------------------------------------------ state

    def down(self, t: float) -> bool:
        """True while the whole service is stopped."""
        return any(a <= t < b for a, b in self.outages)

    def on_mask(self) -> int:
        return sum(1 << i for i, on in enumerate(self.on) if on)

    def _switch(self, camera: int, on: bool) -> None:
        if camera < 0:
            self.on = [on] * len(self.cams)
        elif camera < len(self.cams):
            self.on[camera] = on

    def _events_until(self, t: float) -> None:
        while self.next_event < len(self.events) and self.events[self.next_event].t_s <= t + EPS_S:
            e = self.events[self.next_event]
            self._switch(e.camera, e.on)
            self.next_event += 1

    def _live_fault(self, cmd: m.FaultCommand, k: int) -> None:
        """A live camera-off or positioning-off fault (``fleet fault``), from tick ``k`` on."""
        live = faults.from_command(cmd, k, self.s)
        if live is None or live[0].kind not in ("camera-off", "positioning-off"):
            return
        f = live[0]
        a, b = f.start * self.tick_s, min(f.end, self.s.ticks + 1) * self.tick_s
        if f.kind == "positioning-off":
            self.outages = tuple(sorted((*self.outages, (a, b))))
        else:
            new = [CameraEventSpec(a, f.camera, False), CameraEventSpec(b, f.camera, True)]
            self.events = self.events[: self.next_event] + sorted((*self.events[self.next_event :], *new), key=lambda e: e.t_s)

    # ------------------------------------------------------------------ cameras

    def _pose_at(self, cur: m.Truth, t: float) -> tuple[float, float, float]:
        dt = t - cur.t_s
        if abs(dt) <= EPS_S:
            return cur.x, cur.y, cur.theta
        p = self.prev.get(cur.robot_id)
        if dt > 0 or p is None or p.t_s >= cur.t_s or t < p.t_s:
            return arc(cur.x, cur.y, cur.theta, cur.v, cur.w, dt)  # extrapolate (first tick only)
        f = (t - p.t_s) / (cur.t_s - p.t_s)
        return p.x + f * (cur.x - p.x), p.y + f * (cur.y - p.y), p.theta + f * wrap(cur.theta - p.theta)

    def _capture(self, ci: int, t_c: float, vehicles: list[tuple[int, float, float, float]]) -> None:
        cam = self.cams[ci]
        self.counts["frames"] += 1
        seen = [v for v in vehicles if cam.sees(v[1], v[2])]
        n = len(seen)
        if n == 0:
            return
        rng = self.rngs[ci]
        u_det = rng.random(n)
        z = rng.standard_normal((n, 3))
        u_mix = rng.random(n)
        j_mix = rng.integers(0, max(n - 1, 1), n)
        for i, (rid, x, y, th) in enumerate(seen):
            if u_det[i] >= cam.detection_prob:
                self.counts["missed"] += 1
                continue
            sp, st = cam.sigma(x, y)
            mx, my, mth = self.calib[ci].apply(cam, x, y, th)
            label = rid
            if n > 1 and u_mix[i] < cam.mixup_prob:
                j = int(j_mix[i])
                label = seen[j + (j >= i)][0]
                self.counts["mixups"] += 1
            self.counts["detections"] += 1
            self.pending.append(
                Detection(
                    t_c + cam.latency_s,
                    t_c,
                    ci,
                    label,
                    mx + sp * float(z[i, 0]),
                    my + sp * float(z[i, 1]),
                    wrap(mth + st * float(z[i, 2])),
                    sp,
                    st,
                    cam.edge_distance(x, y),
                )
            )

    # ------------------------------------------------------------------ fusion center

    def _broadcast(self, k1: int, t_out: float) -> list[PoseFix]:
        ready = [d for d in self.pending if d.ready_t <= t_out + EPS_S]
        self.pending = [d for d in self.pending if d.ready_t > t_out + EPS_S]
        by_id: dict[int, list[Detection]] = {}
        for d in ready:
            by_id.setdefault(d.robot_id, []).append(d)
        poses = []
        for rid in sorted(by_id):
            ds = by_id[rid]
            newest = max(d.capture_t for d in ds)
            group = sorted((d for d in ds if newest - d.capture_t <= self.sync_tol + EPS_S), key=lambda d: d.camera)
            f, conflict = fuse(group, self.last_xy.get(rid), GATE, self.tolerance_m, self.feather_m)
            self.counts["conflicts"] += conflict
            self.last_xy[rid] = (f.x, f.y)
            poses.append(PoseFix(rid, k1, t_out, f.capture_t, f.x, f.y, f.theta, f.sigma_pos, f.sigma_theta, f.cameras))
        self.counts["broadcasts"] += 1
        self.counts["poses_sent"] += len(poses)
        return poses

    # ------------------------------------------------------------------ node

    def tick(self, k: int, inbox: list[m.Message]) -> list[m.Message]:
        t_k = k * self.tick_s
        cur: dict[int, m.Truth] = {}
        for msg in inbox:
            if isinstance(msg, m.Truth):
                cur[msg.robot_id] = msg
            elif isinstance(msg, CameraCommand):
                self._switch(msg.camera, msg.on)
            elif isinstance(msg, m.FaultCommand):
                self._live_fault(msg, k)
        frames = []
        for ci, cam in enumerate(self.cams):
            while cam.capture_time(self.next_frame[ci]) <= t_k + EPS_S:
                frames.append((cam.capture_time(self.next_frame[ci]), ci))
                self.next_frame[ci] += 1
        at: dict[float, list[tuple[int, float, float, float]]] = {}  # poses per capture time
        for t_c, ci in sorted(frames):
            self._events_until(t_c)
            if self.on[ci] and not self.down(t_c):
                if t_c not in at:
                    at[t_c] = [(rid, *self._pose_at(cur[rid], t_c)) for rid in sorted(cur)]
                self._capture(ci, t_c, at[t_c])
        self._events_until(t_k)
        self.prev.update(cur)
        out: list[m.Message] = []
        k1 = k + 1
        t_out = k1 * self.tick_s
        if self.down(t_k):
            self.pending.clear()
        status = (self.on_mask(), not self.down(t_k))
        if status != self.status:
            self.status = status
            out.append(CameraStatus(k1, t_out, status[0], status[1]))
        if k % self.every == 0 and not self.down(t_out):
            out.extend(self._broadcast(k1, t_out))
        return out

    def stats(self, k: int) -> PositioningStats:
        return PositioningStats(k, **self.counts)

    def finish(self) -> list[m.Message]:
        return [self.stats(-1)]
