"""How a run looks in Rerun: colours, robot glyphs and the viewer's layout (blueprint)."""

from __future__ import annotations

import colorsys
from collections.abc import Callable
from typing import Any

import numpy as np

from fleet import nodes
from fleet.scenario import Scenario

Tabs = Callable[[Scenario], list[tuple[str, list[str]]]]
_KIND_TABS: list[tuple[str, Tabs]] = []


def register_tabs(group: str, tabs: Tabs) -> None:
    """Add a kind's time-series plots to the layout: ``tabs(s)`` returns ``(title, entity
    paths)`` of each plot (none for a run it has nothing to show of), shown as the tab group
    ``group`` beside the per-robot, fleet and network ones."""
    _KIND_TABS.append((group, tabs))


def palette(n: int) -> np.ndarray:
    """n distinct RGB colours (golden-angle hues), uint8 (n, 3)."""
    hues = (np.arange(n) * 0.618033988749895) % 1.0
    return np.array([[int(255 * c) for c in colorsys.hsv_to_rgb(h, 0.7, 0.85)] for h in hues], dtype=np.uint8).reshape(n, 3)


def triangles(q: np.ndarray, size_m: float) -> np.ndarray:
    """Closed oriented triangles (n, 4, 2) for poses q (n, 3): nose along the heading."""
    x, y, th = q[:, 0], q[:, 1], q[:, 2]
    ang = np.stack([th, th + 2.5, th - 2.5, th], axis=1)
    rad = np.array([1.6, 1.0, 1.0, 1.6]) * size_m
    return np.stack([x[:, None] + rad * np.cos(ang), y[:, None] + rad * np.sin(ang)], axis=-1)


VIEW_MARGIN_M = 5.0  # around the start box and the target's whole path: the flock around the target


def arena_bounds(s: Scenario) -> tuple[tuple[float, float], tuple[float, float]]:
    """The arena view's default frame: the start box and the target's path over the whole
    run, with a margin, so the flock stays in frame from the first tick to the last."""
    (x0, x1), (y0, y1) = s.arena.init_x_m, s.arena.init_y_m
    xs, ys = [x0, x1], [y0, y1]
    for strips in nodes.outlines(s).values():
        for strip in strips:
            xs += [p[0] for p in strip]
            ys += [p[1] for p in strip]
    m = VIEW_MARGIN_M + s.flocking.R_d_m
    return (min(xs) - m, max(xs) + m), (min(ys) - m, max(ys) + m)


def blueprint(s: Scenario) -> Any:
    """The layout: the arena beside the time-series plots (per robot, fleet, network)."""
    import rerun.blueprint as rrb  # rerun is heavy: only a process that records loads it

    def ts(name: str, *contents: str) -> Any:
        return rrb.TimeSeriesView(name=name, origin="/", contents=list(contents))

    own = [rrb.Tabs(*(ts(title, *ents) for title, ents in got), name=group) for group, fn in _KIND_TABS if (got := fn(s))]
    plots = rrb.Vertical(
        *own,
        rrb.Tabs(
            ts("Tracking error ||q - q_s|| [m]", "per_robot/tracking_error_m"),
            ts("Speed v and command v_c [m/s]", "per_robot/v_mps"),
            ts("Turn rate w and command w_c [rad/s]", "per_robot/w_rps"),
            ts("L1 estimates sigma_hat_v, sigma_hat_w", "per_robot/sigma_hat"),
            ts("Neighbours in use, stale, forgotten so far", "per_robot/neighbours"),
            name="Per robot",
        ),
        rrb.Tabs(
            ts("Min distances [m]", "fleet/min_distance_m"),
            ts("Components / connectivity", "fleet/components", "fleet/relative_connectivity"),
            ts("Deviation energy [m^2]", "fleet/deviation_energy"),
            name="Fleet",
        ),
        rrb.Tabs(
            ts("Radio totals", "network/totals"),
            ts("Last radio period", "network/period"),
            ts("Latency [ms]", "network/latency_ms"),
            name="Network",
        ),
    )
    arena = rrb.Vertical(
        rrb.Spatial2DView(name="Arena", origin="/arena", contents="$origin/**", visual_bounds=_bounds(rrb, s)),
        rrb.TextLogView(name="Events", origin="/events"),
        row_shares=[5, 1],
    )
    return rrb.Blueprint(
        rrb.Horizontal(arena, plots, column_shares=[3, 2]),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="expanded"),
    )


def _bounds(rrb: Any, s: Scenario) -> Any:
    (x0, x1), (y0, y1) = arena_bounds(s)
    return rrb.VisualBounds2D(x_range=[x0, x1], y_range=[y0, y1])
