"""Spatial cells: the part of the arena a robot listens to (pure functions).

The arena is cut into square cells of side ``cell_m``. A *spatial* message (a robot's
simulator state) is published under its sender's cell, taken from the true position in its
emulation header: the position the radio's range gate uses (:mod:`fleet.sim.radio`). A
receiver subscribes to the cells of its :class:`Area`: every cell that meets the square of
half-side ``range_m + margin_m`` around the area's *anchor* and the disk that holds every
point within range of a receiver within the margin (:func:`area`).

Coverage. While the receiver is within ``margin_m`` (max-norm) of its anchor, every sender
within ``range_m`` of it lies in a cell of the area, so the area never hides a message the
range gate would let through (:func:`covers`; tested). Hysteresis. :func:`follow` moves the
anchor to the robot only once the robot is more than ``margin_m / 2`` from it: half the
margin is left for the travel until the next area takes effect (one tick), and a robot
that wanders about a cell boundary does not re-declare its subscriptions at every tick.

Cells are numbered ``(cx, cy) = (floor(x / cell_m), floor(y / cell_m))``, clipped to
``+-CELL_LIMIT``; their names on the wire (:func:`cell_id`, :func:`chunk`) are :mod:`fleet.wire.cellid`'s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from fleet.wire.cellid import CELL_LIMIT, NO_CELL, Cell, cell_from_id, cell_id, chunk, parse_chunk  # noqa: F401 (re-exported)


def _clipped(q: float) -> int:
    """The cell index of quotient ``q`` (coordinate over cell side), clipped to +-CELL_LIMIT; an
    infinite one (a huge coordinate over a cell under 1 m) is clipped, never floored."""
    return CELL_LIMIT if q >= CELL_LIMIT else -CELL_LIMIT if q < -CELL_LIMIT else math.floor(q)


def cell_of(x: float, y: float, cell_m: float) -> Cell:
    """The cell that holds point ``(x, y)`` (clipped to ``+-CELL_LIMIT`` cells)."""
    qx, qy = x / cell_m, y / cell_m
    if -CELL_LIMIT <= qx < CELL_LIMIT and -CELL_LIMIT <= qy < CELL_LIMIT:
        return (math.floor(qx), math.floor(qy))
    return (_clipped(qx), _clipped(qy))


def square(x: float, y: float, half_m: float, cell_m: float) -> frozenset[Cell]:
    """Every cell that meets the square of half-side ``half_m`` centred on ``(x, y)``."""
    x0, y0 = cell_of(x - half_m, y - half_m, cell_m)
    x1, y1 = cell_of(x + half_m, y + half_m, cell_m)
    return frozenset((i, j) for i in range(x0, x1 + 1) for j in range(y0, y1 + 1))


MAX_AREA_SIDE = 32  # cells a side at most; a wider area (a range of many cells) is every cell


def span(x: float, y: float, half_m: float, cell_m: float) -> int:
    """How many cells a side the square of :func:`square` has (without building it)."""
    x0, y0 = cell_of(x - half_m, y - half_m, cell_m)
    x1, y1 = cell_of(x + half_m, y + half_m, cell_m)
    return max(x1 - x0, y1 - y0) + 1


@dataclass(frozen=True)
class Area:
    """The cells a receiver listens to, around ``anchor``, for radio range ``range_m``;
    ``cells`` is ``None`` for every cell: a range wider than :data:`MAX_AREA_SIDE` cells
    (a live ``fleet impair --range-m 1e6`` would otherwise have every robot build a set of
    10^10 cells and subscribe to them)."""

    anchor_x: float
    anchor_y: float
    range_m: float
    cells: frozenset[Cell] | None


def meets_disk(c: Cell, x: float, y: float, radius_m: float, cell_m: float) -> bool:
    """True if cell ``c`` has a point within ``radius_m`` of ``(x, y)`` (its nearest point)."""
    dx = max(c[0] * cell_m - x, 0.0, x - (c[0] + 1) * cell_m)
    dy = max(c[1] * cell_m - y, 0.0, y - (c[1] + 1) * cell_m)
    return math.hypot(dx, dy) <= radius_m


def disk(x: float, y: float, radius_m: float, cell_m: float) -> frozenset[Cell]:
    """Every cell that meets the disk of radius ``radius_m`` centred on ``(x, y)``."""
    return frozenset(c for c in square(x, y, radius_m, cell_m) if meets_disk(c, x, y, radius_m, cell_m))


DISK_SLACK = 1e-9  # relative: the area's disk a hair wider than coverage needs, for rounding


def area(x: float, y: float, range_m: float, margin_m: float, cell_m: float) -> Area:
    """The area anchored at ``(x, y)``: the cells that meet both the square of half-side
    ``range_m + margin_m`` and the disk of radius ``range_m + margin_m * sqrt(2)`` (a receiver
    within ``margin_m``, max-norm, of the anchor is at most ``margin_m * sqrt(2)`` from it, so
    every sender within range of it lies in both). The disk leaves out the square's corner
    cells: with cells of one radio range, 12 cells instead of 16 where the anchor is near a
    cell corner, and 9 where it is near a centre."""
    half = range_m + margin_m
    if span(x, y, half, cell_m) > MAX_AREA_SIDE:
        return Area(x, y, range_m, None)
    radius = (range_m + margin_m * math.sqrt(2.0)) * (1.0 + DISK_SLACK)
    return Area(x, y, range_m, square(x, y, half, cell_m) & disk(x, y, radius, cell_m))


def follow(a: Area | None, x: float, y: float, range_m: float, margin_m: float, cell_m: float) -> Area:
    """The area for a receiver now at ``(x, y)``: ``a`` itself while the receiver is within
    ``margin_m / 2`` of its anchor and the range is unchanged, else a new area anchored here."""
    if a is not None and a.range_m == range_m and max(abs(x - a.anchor_x), abs(y - a.anchor_y)) <= 0.5 * margin_m:
        return a
    return area(x, y, range_m, margin_m, cell_m)


def covers(a: Area, x: float, y: float, cell_m: float) -> bool:
    """True if every point within ``a.range_m`` of ``(x, y)`` lies in a cell of ``a``."""
    return a.cells is None or disk(x, y, a.range_m, cell_m) <= a.cells
