"""The views of a run: :class:`Views` turns the fleet's state (a
:class:`fleet.recording.frame.FleetFrame`) into Rerun archetypes, one ``log`` call per entity
per tick with robot ``i`` as instance ``i`` of each batch: the arena (robots, simulators,
velocities, target, fixes, contacts, trails, cameras, radio links), the fleet metrics, the
per-robot series and the network counters, each with its static style logged once at the
start; the ``*_event`` functions word the lines of the ``events`` text log. It holds no Rerun
import of its own: the sink hands it the ``rerun`` module it imported (rerun is heavy: only a
process that records loads it).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from typing import Any, Protocol

import numpy as np

from fleet import nodes, plugins
from fleet.analysis import metrics
from fleet.recording.frame import FleetFrame, Pair
from fleet.recording.style import palette, triangles
from fleet.scenario import Scenario
from fleet.wire import messages as m

ROBOT_SERIES = (  # entity and its per-robot series (robot i is instance i, then n + i, ...)
    ("per_robot/tracking_error_m", ("||q - q_s||",)),
    ("per_robot/v_mps", ("v", "v_c")),
    ("per_robot/w_rps", ("w", "w_c")),
    ("per_robot/sigma_hat", ("sigma_hat_v", "sigma_hat_w")),
    ("per_robot/neighbours", ("neighbours", "stale", "forgotten")),  # in use, of those stale, forgotten so far
)
NETWORK_TOTALS = ("sent", "heard", "delivered", "dropped_range", "dropped_loss", "dropped_fault", "forgotten")
PERIOD_COUNTS = ("heard", "delivered", "dropped_range", "dropped_loss")  # LinkReplay.hear's counts
LATENCY_PERCENTILES = (50, 90, 99)
MIN_DISTANCES = ("robot-robot", "robot-target", "simulator-simulator")  # FleetFrame.proximity's order
IMPAIR_FIELDS = ("loss", "burst_len", "latency_ms", "jitter_ms", "range_m")  # negative: left as it was

# line and point sizes [m]: thin enough not to hide robots a body radius apart
LINE_RADIUS_M = 0.02  # robot glyphs, trails, links, start box
ARROW_RADIUS_M = 0.03  # velocity arrows
OUTLINE_RADIUS_M = 0.03  # the kinds' static outlines (e.g. the target's path)
CAMERA_RADIUS_M = 0.025  # camera footprints
FIX_RADIUS_M = 0.06  # camera pose fixes: bigger than a line, smaller than a body
SIMULATOR_RADIUS = 0.3  # of the body radius: a simulator's dot sits inside its robot's body
CONTACT_MARK_RADII = 2  # body radii: the mark covers both bodies in contact
SERIES_WIDTH = 1.5  # px, measured series
COMMAND_WIDTH = 1.0  # px, command series (``*_c``): thinner than what they command
# alpha of what is drawn in a robot's colour
BODY_ALPHA = 70  # body discs: the triangles and links stay visible through them
TRAIL_ALPHA = 110  # trails: behind the robots, not over them
# colours
TARGET_RGB = (20, 20, 20)
TARGET_ARROW_RGB = (0, 0, 0)
OUTLINE_RGB = (90, 90, 90)
START_BOX_RGB = (180, 180, 180)
CAMERA_ON_RGB = (60, 120, 200)
CAMERA_OFF_RGB = (170, 170, 170)
LINK_BOTH_WAYS_RGB = (40, 170, 60)
LINK_ONE_WAY_RGB = (235, 150, 30)
CONTACT_RGBA = (230, 0, 0, 160)
MIN_DISTANCE_RGB = ((200, 40, 40), (40, 40, 200), (40, 160, 40))  # as MIN_DISTANCES


def _with_alpha(colors: np.ndarray, alpha: int) -> np.ndarray:
    return np.c_[colors, np.full(len(colors), alpha, np.uint8)]


def _lighter(colors: np.ndarray) -> np.ndarray:
    """Halfway to white (uint8, no overflow)."""
    return colors // 2 + 127


class KindView(Protocol):
    """A vehicle kind's own views (registered with :func:`register_view`): ``static()`` once,
    ``tick(msgs)`` with every tick's messages (the timeline is set by the sink)."""

    def static(self) -> None: ...

    def tick(self, msgs: list[Any]) -> None: ...


_KIND_VIEWS: list[Callable[[Any, Any, Scenario], KindView | None]] = []


def register_view(factory: Callable[[Any, Any, Scenario], KindView | None]) -> None:
    """Add a kind's views: ``factory(rr, rec, s)`` returns them, or ``None`` for a run
    they have nothing to show of."""
    _KIND_VIEWS.append(factory)


def kind_views(rr: Any, rec: Any, s: Scenario) -> list[KindView]:
    """The registered kinds' views of a run of ``s``."""
    plugins.load()
    return [v for f in _KIND_VIEWS if (v := f(rr, rec, s)) is not None]


class Views:
    """Logs the views of a run to ``rec`` (a ``rerun.RecordingStream``; ``rr`` is the ``rerun`` module)."""

    def __init__(self, rr: Any, rec: Any, s: Scenario):
        self.rr = rr
        self.rec = rec
        self.s = s
        self.n = s.run.robots
        self.colors = palette(self.n)
        self.body_radius_m = s.arena.body_radius_m
        outlines = nodes.outlines(s)
        self.cameras = outlines.pop("cameras", [])  # coloured by which cameras are on (cameras())
        self.outlines = outlines  # a kind's static shapes, e.g. the target's path
        self._contacts_shown = False  # arena/contacts shows some pair (to be cleared when none is left)

    # -------------------------------------------------------------- static part

    def static(self) -> None:
        """Every view's static style (names, colours, sizes) and static shapes."""
        rr, rec, s, n, colors = self.rr, self.rec, self.s, self.n, self.colors
        labels = [str(i) for i in range(n)]
        r_b = self.body_radius_m
        rec.log(
            "arena/robots",
            rr.LineStrips2D.from_fields(labels=labels, colors=colors, radii=LINE_RADIUS_M, show_labels=True),
            rr.Points2D.from_fields(radii=r_b, colors=_with_alpha(colors, BODY_ALPHA)),
            static=True,
        )
        rec.log("arena/simulators", rr.Points2D.from_fields(radii=SIMULATOR_RADIUS * r_b, colors=_lighter(colors)), static=True)
        rec.log(
            "arena/velocity",
            rr.Arrows2D.from_fields(colors=np.r_[colors, np.array([TARGET_ARROW_RGB], np.uint8)], radii=ARROW_RADIUS_M),
            static=True,
        )
        rec.log(
            "arena/target",
            rr.Points2D.from_fields(radii=s.target.body_radius_m, colors=[TARGET_RGB], labels=["target"], show_labels=True),
            static=True,
        )
        rec.log("arena/fixes", rr.Points2D.from_fields(radii=FIX_RADIUS_M), static=True)
        rec.log(
            "arena/trails", rr.LineStrips2D.from_fields(colors=_with_alpha(colors, TRAIL_ALPHA), radii=LINE_RADIUS_M), static=True
        )
        for name, strips in sorted(self.outlines.items()):
            rec.log(f"arena/{name}", rr.LineStrips2D(strips, colors=[OUTLINE_RGB], radii=OUTLINE_RADIUS_M), static=True)
        (x0, x1), (y0, y1) = s.arena.init_x_m, s.arena.init_y_m
        rec.log(
            "arena/start_box",
            rr.LineStrips2D([[(x0, y0), (x1, y0), (x1, y1), (x0, y1), (x0, y0)]], colors=[START_BOX_RGB], radii=LINE_RADIUS_M),
            static=True,
        )
        for ent, whats in ROBOT_SERIES:
            rec.log(
                ent,
                rr.SeriesLines(
                    names=[f"{w} robot {i}" for w in whats for i in range(n)],
                    colors=np.tile(colors, (len(whats), 1)),
                    widths=[COMMAND_WIDTH if w.endswith("_c") else SERIES_WIDTH for w in whats for _ in range(n)],
                ),
                static=True,
            )
        rec.log("fleet/min_distance_m", rr.SeriesLines(names=list(MIN_DISTANCES), colors=list(MIN_DISTANCE_RGB)), static=True)
        rec.log("network/totals", rr.SeriesLines(names=list(NETWORK_TOTALS)), static=True)
        rec.log("network/period", rr.SeriesLines(names=list(PERIOD_COUNTS)), static=True)
        rec.log("network/latency_ms", rr.SeriesLines(names=[f"p{p}" for p in LATENCY_PERCENTILES]), static=True)

    # -------------------------------------------------------------- arena

    def arena(self, f: FleetFrame) -> None:
        """Robots, simulators, velocity arrows (1 s long; the target's last) and the target."""
        rr, rec, q = self.rr, self.rec, f.q
        rec.log("arena/robots", rr.LineStrips2D(triangles(q, self.body_radius_m)), rr.Points2D(q[:, :2]))
        rec.log("arena/simulators", rr.Points2D(f.qs[:, :2]))
        th, vv = q[:, 2], f.v[:, 0]
        tx, ty, tth, tv = f.target
        origins = np.r_[q[:, :2], [[tx, ty]]]
        vectors = np.r_[np.c_[vv * np.cos(th), vv * np.sin(th)], [[tv * math.cos(tth), tv * math.sin(tth)]]]
        rec.log("arena/velocity", rr.Arrows2D(origins=origins, vectors=vectors))
        rec.log("arena/target", rr.Points2D([[tx, ty]]))

    def cameras_on(self, mask: int | None) -> None:
        """The camera footprints, grey when off (``mask`` None: all on)."""
        if not self.cameras:
            return
        on = [mask is None or bool(mask >> i & 1) for i in range(len(self.cameras))]
        strips = [poly + poly[:1] for poly in self.cameras]
        colors = [CAMERA_ON_RGB if o else CAMERA_OFF_RGB for o in on]
        self.rec.log(
            "arena/cameras",
            self.rr.LineStrips2D(
                strips, colors=colors, radii=CAMERA_RADIUS_M, labels=[f"camera {i}" for i in range(len(strips))]
            ),
        )

    def contacts(self, f: FleetFrame, pairs: set[Pair]) -> None:
        """A mark midway between each pair in contact (cleared once when none is left)."""
        if pairs or self._contacts_shown:
            xy, tgt = f.q[:, :2], f.target[:2]
            mids = [(xy[a] + (tgt if b < 0 else xy[b])) / 2 for a, b in sorted(pairs)]
            self.rec.log(
                "arena/contacts",
                self.rr.Points2D(
                    np.array(mids).reshape(-1, 2), radii=CONTACT_MARK_RADII * self.body_radius_m, colors=[CONTACT_RGBA]
                ),
            )
            self._contacts_shown = bool(pairs)

    def trails(self, f: FleetFrame) -> None:
        self.rec.log("arena/trails", self.rr.LineStrips2D(np.stack(list(f.trail), axis=1)))

    def fixes(self, fixes: list[tuple[int, float, float]]) -> None:
        arr = np.array(fixes)
        ids = arr[:, 0].astype(int) % max(self.n, 1)
        self.rec.log("arena/fixes", self.rr.Points2D(arr[:, 1:3], colors=self.colors[ids]))

    def links(self, k1: int, delivered: list[tuple[int, int]], counts: np.ndarray, f: FleetFrame) -> None:
        """The links delivered in the last radio period (both ways / one way), their (src, dst)
        ids, and what the period's links did (``network/period``)."""
        both = set(delivered)
        segs, colors, seen = [], [], set()
        for a, b in delivered:
            key = (min(a, b), max(a, b))
            if key in seen:
                continue
            seen.add(key)
            segs.append((f.q[a, :2], f.q[b, :2]))
            colors.append(LINK_BOTH_WAYS_RGB if (b, a) in both else LINK_ONE_WAY_RGB)
        src = np.array([a for a, _ in delivered], dtype=np.int32)
        dst = np.array([b for _, b in delivered], dtype=np.int32)
        self.rec.log(
            "arena/links",
            self.rr.LineStrips2D(np.array(segs).reshape(-1, 2, 2), colors=colors or None, radii=LINE_RADIUS_M),
            self.rr.AnyValues(tick=[k1], src=src, dst=dst),
        )
        self.rec.log("network/period", self.rr.Scalars(counts.astype(np.float64)))

    # -------------------------------------------------------------- series

    def min_distances(self, mins: list[float]) -> None:
        self.rec.log("fleet/min_distance_m", self.rr.Scalars([v if math.isfinite(v) else np.nan for v in mins]))

    def radio_graph(self, f: FleetFrame) -> None:
        """Components and relative connectivity of the radio-range graph, deviation energy."""
        rr, rec, s, n, xy = self.rr, self.rec, self.s, self.n, f.q[:, :2]
        comps = metrics.components(xy, s.radio.range_m)
        rec.log("fleet/components", rr.Scalars(comps))
        rec.log("fleet/relative_connectivity", rr.Scalars((n - comps) / (n - 1) if n > 1 else 1.0))
        rec.log("fleet/deviation_energy", rr.Scalars(metrics.deviation_energy(xy, s.flocking.r_i_m, s.flocking.r_d_m)))

    def per_robot(self, f: FleetFrame) -> None:
        t = f.telem
        err = np.hypot(f.q[:, 0] - f.qs[:, 0], f.q[:, 1] - f.qs[:, 1])
        cols = (
            err,
            np.r_[f.v[:, 0], t[:, 2]],
            np.r_[f.v[:, 1], t[:, 3]],
            np.r_[t[:, 4], t[:, 5]],
            np.r_[t[:, 6], t[:, 7], t[:, 8]],
        )
        for (ent, _), col in zip(ROBOT_SERIES, cols):
            self.rec.log(ent, self.rr.Scalars(col))

    def network(self, stats: dict[int, m.RadioStats]) -> None:
        """Cumulative counters of every robot's radio and the latency percentiles."""
        st = list(stats.values())
        tot = [float(sum(getattr(x, k) for x in st)) for k in NETWORK_TOTALS]
        self.rec.log("network/totals", self.rr.Scalars(tot))
        summ = metrics.radio_summary(_StatsOnly(stats))
        lat = [summ.get(f"radio_latency_p{p}_ms", np.nan) for p in LATENCY_PERCENTILES]
        if any(math.isfinite(x) for x in lat):
            self.rec.log("network/latency_ms", self.rr.Scalars(lat))

    def events(self, events: list[str]) -> None:
        self.rec.log("events", self.rr.TextLog("; ".join(events), level="INFO"))


# ------------------------------------------------------------------ events


def camera_event(mask: int, service_on: bool, cameras: int) -> str:
    """Which cameras are on (camera 0 first), for ``cameras`` cameras."""
    return f"cameras on: {bin(mask)[2:].zfill(cameras or 1)[::-1]}" + ("" if service_on else " (service down)")


def alive_event(i: int, back: bool) -> str:
    return f"robot {i} {'is back' if back else 'sent no truth (stopped or crashed)'}"


def contact_event(new: Iterable[Pair]) -> str:
    return "contact: " + ", ".join(f"robot {a} - {'target' if b < 0 else f'robot {b}'}" for a, b in new)


def fault_event(change: str, spec: str) -> str:
    """A scheduled fault that begins or ends (:meth:`fleet.scenario.faults.Schedule.changes`)."""
    return f"fault {'begins' if change == 'start' else 'ends'}: {spec}"


def impair_event(imp: m.Impair) -> str:
    changed = {f: getattr(imp, f) for f in IMPAIR_FIELDS if getattr(imp, f) >= 0}
    return "radio impaired: " + ", ".join(f"{a}={b:g}" for a, b in changed.items())


class _StatsOnly:
    """Just enough of a Record for :func:`fleet.analysis.metrics.radio_summary`."""

    def __init__(self, stats: dict[int, m.RadioStats]):
        self.stats = stats
