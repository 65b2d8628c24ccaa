"""Rerun recording of a run: live view, ``.rrd`` file, review, metrics and figures.

:class:`RerunSink` gets every message published in a tick (``observe(k, msgs)``) and logs,
on one ``sim_time`` timeline (a duration, t = (k + 1) * tick_s, the stamp of the messages
of tick k), **batched per tick**: one ``log`` call per archetype per tick, never one per
robot; robot ``i`` is instance ``i`` of each batch. Entities:

* ``arena/robots`` true poses as oriented triangles with labels, and the robots'
  body discs (radius = body radius, same entity); ``arena/simulators`` the virtual simulators;
  ``arena/velocity`` velocity arrows (1 s long; the target's last); ``arena/target`` and
  its planned path ``arena/target/path``; ``arena/fixes`` the camera pose fixes;
  ``arena/links`` the radio links delivered in the last radio period (green both ways,
  orange one way; also the ``src``/``dst`` ids); ``arena/contacts`` pairs in physical
  contact (distance < 2 body radius; robot-target: sum of radii); ``arena/trails`` the last
  10 s of every robot's path (once a second); ``arena/cameras`` the camera footprints
  (grey when off); ``arena/start_box``;
* ``per_robot/...`` one series per robot (named ``v robot 3`` etc.): tracking error
  ||q - q_s||, v with v_c, w with w_c, the L1 estimates sigma_hat_v with sigma_hat_w,
  neighbour count;
* ``fleet/...`` min distances (robot-robot, robot-target, simulator-simulator),
  components and relative connectivity of the radio-range graph, deviation energy;
* ``network/...`` cumulative sent / heard / delivered / dropped by cause and latency
  percentiles (from the robots' RadioStats), and per radio period what the links did;
* ``events`` text log: contacts, radio impairments, scheduled faults, camera switches, robots that stop
  reporting;
* ``robots/<i>`` static facts of robot i (colour, start pose, drawn plant channels);
* ``scenario``, ``run`` and ``record/...``: the record layer that makes the file a
  complete record of the run (see :mod:`fleet.recording.readback`).

The delivered links are derived, not reported: the radio's decision is a pure function of
(seed, sender, receiver, message, distance, link state) (:func:`fleet.sim.radio.decide`), so
the recorder replays it on the simulator states it sees and the receivers' true poses
(exact while latency is zero; with latency a link is drawn when the state was sent, not
when it arrived).

The ``.rrd`` is written without a footer while the run lasts (the footer's chunk manifest
would grow in memory with every chunk) and flushed at least once a second of sim time;
``close()`` compacts it and adds the footer (``rerun rrd optimize``). After a crash the
file is readable up to its last flush (:mod:`fleet.recording.readback`).

Every Rerun server binds 127.0.0.1; the viewer is started by us (``--bind 127.0.0.1``) with
analytics disabled. Robots never import this module.

The parts: :class:`fleet.recording.frame.FleetFrame` (the fleet's state at the current tick),
:class:`fleet.recording.views.Views` (the entities above, drawn from the frame),
:class:`fleet.recording.record_layer.RecordLayer` (``scenario``, ``run``, ``record/...``) and
:class:`fleet.recording.links.LinkReplay` (the delivered links); :class:`RerunSink` sets up
the recording stream, logs the static part, drives the parts tick by tick and closes.
"""

from __future__ import annotations

import subprocess
import time
import uuid
from pathlib import Path
from typing import Any

import numpy as np

from fleet import nodes
from fleet.recording import views
from fleet.recording.frame import FleetFrame, TickNews
from fleet.recording.links import LinkReplay
from fleet.recording.record_layer import RecordLayer
from fleet.recording.style import blueprint
from fleet.recording.tools import RecorderError, check_url, finalize, quiet_stderr, start_viewer
from fleet.scenario import Scenario, faults
from fleet.wire.messages import FaultCommand, LinkImpair

TIMELINE = "sim_time"
TRAIL_EVERY_S = 1.0  # sim time between redraws of the trails
FLUSH_EVERY_S = 1.0  # sim time between explicit flushes (the SDK also flushes every 200 ms of wall time)
CLOSE_FLUSH_TIMEOUT_S = 20.0  # an unreachable viewer must not hang the end of a run
RECORDING_ID_HEX = 12  # random hex digits of a default recording id: unique enough among one's runs


def _every(period_s: float, tick_s: float) -> int:
    """A period in ticks (at least one)."""
    return max(1, int(round(period_s / tick_s)))


class RerunSink:
    """Logs a run to Rerun: ``observe(k, msgs)`` once per tick, then ``close()``.

    Parameters
    ----------
    scenario
        The run's resolved scenario (logged as JSON; the recording is self-contained).
    rrd_path
        Save to this ``.rrd`` file (written incrementally; readable after a crash).
    url
        Stream to a running viewer/server (``rerun+http://127.0.0.1:9876/proxy``).
    spawn_viewer
        Start a native viewer on 127.0.0.1 and stream to it (needs a display).
    recording_id, application_id
        Processes logging to one recording share both.
    seed
        The run's seed (default: the scenario's); drives the radio replay.
    info
        Facts about the run to keep in the ``run`` document (transport, clock, ...).
    finalize
        On ``close()``, compact the file and give it its footer (``rerun rrd optimize``).
        Without that (or after a crash) the file is still complete up to its last flush.
    """

    def __init__(
        self,
        scenario: Scenario,
        *,
        rrd_path: str | Path | None = None,
        url: str | None = None,
        spawn_viewer: bool = False,
        recording_id: str | None = None,
        application_id: str = "fleet",
        seed: int | None = None,
        info: dict[str, Any] | None = None,
        finalize: bool = True,
    ):
        import rerun as rr  # rerun is heavy: only a process that records loads it (the parts get it from here)

        self.rr = rr
        s = self.s = scenario
        self.seed = s.run.seed if seed is None else int(seed)
        self.tick_s = s.run.tick_s
        self.recording_id = recording_id or f"{s.name or 'fleet'}-{uuid.uuid4().hex[:RECORDING_ID_HEX]}"
        self.viewer: subprocess.Popen[bytes] | None = None
        self.rrd_path: Path | None = None if rrd_path is None else Path(rrd_path)
        self.rec = self._stream(application_id, url, spawn_viewer)
        self.finalize = finalize
        self.closed = False
        self.ticks_observed = 0
        self.ticks_undrawn = 0  # ticks observed with draw=False
        self.last_tick = 0
        self.t0_wall = time.perf_counter()
        self._record = RecordLayer(rr, self.rec)
        self._frame = FleetFrame(s)
        self._faults = faults.schedule(s)
        self._views = views.Views(rr, self.rec, s)
        self._kind_views = views.kind_views(rr, self.rec, s)
        self._radio = LinkReplay(s, self.seed)
        self._radio_every = _every(s.radio.period_s, self.tick_s)
        self._trail_every = _every(TRAIL_EVERY_S, self.tick_s)
        self._flush_every = _every(FLUSH_EVERY_S, self.tick_s)
        self._static(info or {})

    def _stream(self, application_id: str, url: str | None, spawn_viewer: bool) -> Any:
        """The recording stream, to every sink asked for (viewer started if asked)."""
        rr, s = self.rr, self.s
        sinks: list[Any] = []
        if url:
            check_url(url)
            sinks.append(rr.GrpcSink(url))
        if spawn_viewer:
            self.viewer, port = start_viewer()
            sinks.append(rr.GrpcSink(f"rerun+http://127.0.0.1:{port}/proxy"))
        if self.rrd_path is not None:
            self.rrd_path.parent.mkdir(parents=True, exist_ok=True)
            # no footer: its chunk manifest is kept in memory for the whole run (grows without
            # bound); close() compacts the file and adds the footer (see finalize)
            sinks.append(rr.FileSink(str(self.rrd_path), write_footer=False))
        if not sinks:
            raise RecorderError("nothing to record to (no rrd_path, url or viewer)")
        rec = rr.RecordingStream(application_id, recording_id=self.recording_id)
        rec.set_log_time_enabled(False)
        rec.set_log_tick_enabled(False)
        with quiet_stderr():  # the SDK warns that a footer-less file reads slower; close() adds it
            rec.set_sinks(*sinks)
        rec.send_recording_name(f"{s.name or 'fleet'} seed {self.seed}")
        rec.send_blueprint(blueprint(s), make_active=True, make_default=True)
        return rec

    # -------------------------------------------------------------- static part

    def _static(self, info: dict[str, Any]) -> None:
        rr, rec, s, n = self.rr, self.rec, self.s, self.s.run.robots
        run = {
            "seed": self.seed,
            "recording_id": self.recording_id,
            "robots": n,
            "ticks": s.ticks,
            "tick_s": self.tick_s,
            "timeline": TIMELINE,
            "rerun_sdk": rr.__version__,
            **info,
        }
        poses = np.asarray(nodes.initial_poses(s, self.seed), dtype=np.float64).reshape(n, 3)
        self._record.start(s, run, poses)
        self._radio.follow({i: (float(x), float(y)) for i, (x, y, _) in enumerate(poses)})
        self._views.static()
        for kv in self._kind_views:
            kv.static()
        for i in range(n):
            facts: dict[str, Any] = {"robot_id": [i], "color_rgb": self._views.colors[i].astype(np.int64), "start_pose": poses[i]}
            facts.update(self._plant_facts(i))
            rec.log(f"robots/{i}", rr.AnyValues(**facts), static=True)
        rec.set_time(TIMELINE, duration=0.0)
        init = nodes.initial_inbox(s)
        self._record.tick(init)
        self._frame.start(poses, init)
        self._views.arena(self._frame)
        self._views.cameras_on(None)
        rec.flush(timeout_sec=0.0)  # the static part first: any readable prefix of the file has it

    def _plant_facts(self, i: int) -> dict[str, Any]:
        try:
            return nodes.vehicle_facts(self.s, self.seed, i)
        except Exception:  # noqa: BLE001 - the facts are a convenience, never a reason to fail
            return {}

    # -------------------------------------------------------------- per tick

    def observe(self, k: int, msgs: list[Any], draw: bool = True) -> None:
        """Log everything published during tick ``k`` (stamped ``(k + 1) * tick_s``).

        ``draw=False`` (a recorder that has fallen behind its run): the data (``record/...``,
        from which :mod:`fleet.recording.readback` rebuilds the run bit for bit) and the
        events are logged, the views are not drawn for this tick (about a quarter of the
        cost; counted in ``ticks_undrawn``)."""
        if self.closed:
            return
        k1 = k + 1
        self.rec.set_time(TIMELINE, duration=k1 * self.tick_s)
        self._record.tick(msgs)
        frame, vw = self._frame, self._views
        news = frame.update(msgs)
        for msg in msgs:  # a live fault, forwarded now: the nodes apply it from the next tick
            if isinstance(msg, FaultCommand) and (live := faults.from_command(msg, k1, self.s)) is not None:
                self._faults = self._faults.plus(*live)
                self._radio.faults = self._faults
            elif isinstance(msg, LinkImpair):
                self._radio.p = self._radio.p.with_link(msg.a, msg.b, msg.loss, msg.latency_ms)
        events: list[str] = [views.fault_event(*c) for c in self._faults.changes(k)]
        for mask, service_on in news.cameras:
            events.append(views.camera_event(mask, service_on, len(vw.cameras)))
            vw.cameras_on(mask)
        if news.seen.any():
            events += [views.alive_event(i, bool(news.seen[i])) for i in news.changed]
            if draw:
                vw.arena(frame)
                self._fleet(k1, events)
        if draw and news.telemetry:
            vw.per_robot(frame)
        self._links(k1, news, events, draw)
        if draw and news.fixes:
            vw.fixes(news.fixes)
        if draw and news.radio_stats:
            vw.network(frame.stats)
        for kv in self._kind_views:
            kv.tick(msgs)
        if events:
            vw.events(events)
        self.ticks_observed += 1
        self.ticks_undrawn += not draw
        self.last_tick = max(self.last_tick, k1)
        if k1 % self._flush_every == 0:
            self.rec.flush(timeout_sec=0.0)  # start writing (not waited for): a crash loses at most this second

    def _fleet(self, k1: int, events: list[str]) -> None:
        """Distances, contacts, the radio-range graph and the trails (a tick with truth)."""
        frame, vw = self._frame, self._views
        mins, pairs, new = frame.proximity()
        vw.min_distances(mins)
        if new:
            events.append(views.contact_event(new))
        vw.contacts(frame, pairs)
        if k1 % self._radio_every == 0:
            vw.radio_graph(frame)
            frame.keep_trail()
        if k1 % self._trail_every == 0 and len(frame.trail) > 1:
            vw.trails(frame)

    def _links(self, k1: int, news: TickNews, events: list[str], draw: bool = True) -> None:
        """Replay the radio on this tick's simulator states, then follow and impair as the robots do."""
        if news.sims:
            delivered, counts = self._radio.hear(news.sims, news.receivers)
            if draw:
                self._views.links(k1, delivered, counts, self._frame)
        self._radio.follow(news.receivers)  # as each robot does at the end of its tick, before this tick's impairments
        for imp in news.impairs:  # robots apply an impairment after hearing that tick's states
            self._radio.impair(imp)
            events.append(views.impair_event(imp))

    @property
    def link_totals(self) -> np.ndarray:
        """Per receiving robot: (heard, delivered, dropped_range, dropped_loss) so far, as replayed."""
        return self._radio.totals.copy()

    # -------------------------------------------------------------- end

    def close(self, wall_s: float | None = None) -> None:
        """Mark the recording complete and flush it (idempotent)."""
        if self.closed:
            return
        self.closed = True
        wall = time.perf_counter() - self.t0_wall if wall_s is None else wall_s
        rec = self.rec
        try:
            rec.flush(timeout_sec=CLOSE_FLUSH_TIMEOUT_S)  # the data, then the end mark after it
            self._record.end(self.last_tick, wall, self.ticks_observed)
            rec.flush(timeout_sec=CLOSE_FLUSH_TIMEOUT_S)
        except Exception:  # noqa: BLE001 - an unreachable viewer must not hang or fail the run
            pass
        rec.disconnect()
        if self.finalize and self.rrd_path is not None and self.rrd_path.exists():
            finalize(self.rrd_path)

    def __enter__(self) -> "RerunSink":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()
