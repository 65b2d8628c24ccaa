"""Spatial cells: coverage of the listening area, hysteresis, key mapping, and that cells
never change what a robot hears within radio range."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import pytest
from hypothesis import given
from hypothesis import strategies as st

from fleet.runtime import inproc
from fleet.scenario import load
from fleet.sim import cells
from fleet.wire import keys
from fleet.wire import messages as m

coord = st.floats(-500.0, 500.0, allow_nan=False)
cell_size = st.floats(0.5, 20.0)
radio_range = st.floats(0.5, 30.0)
margin = st.floats(0.05, 5.0)


@given(
    coord,
    coord,
    radio_range,
    margin,
    cell_size,
    st.floats(0, 1),
    st.floats(-math.pi, math.pi),
    st.floats(0, 1),
    st.floats(-math.pi, math.pi),
)
def test_area_holds_every_sender_in_range_while_within_the_margin(ax, ay, r, mg, c, f1, a1, f2, a2):
    a = cells.area(ax, ay, r, mg, c)
    # the receiver anywhere within `margin` (max-norm) of the anchor ...
    x, y = ax + mg * f1 * math.cos(a1), ay + mg * f1 * math.sin(a1)
    assert cells.covers(a, x, y, c)
    # ... and a sender anywhere within range of it, the disk's rim included
    sx, sy = x + r * f2 * math.cos(a2), y + r * f2 * math.sin(a2)
    assert a.cells is None or cells.cell_of(sx, sy, c) in a.cells
    # and the area is no bigger than the square it is defined by, plus one cell each side, and
    # than MAX_AREA_SIDE cells a side: wider, it is every cell (None)
    side = math.ceil(2 * (r + mg) / c) + 1
    if a.cells is None:
        assert cells.span(ax, ay, r + mg, c) > cells.MAX_AREA_SIDE
    else:
        assert len(a.cells) <= min(side, cells.MAX_AREA_SIDE) ** 2


def test_the_area_leaves_out_the_corner_cells_no_sender_in_range_reaches():
    """Cells of one radio range (8 m, 1 m margin): near a cell corner the square of half-side
    9 m meets 16 cells, of which the 4 corner ones are 11.3 m from the anchor at their
    nearest, beyond the 9.41 m any sender within range of a receiver within the margin can be:
    12 cells; near a cell centre the 9 of the square (each within 5.7 m). And the receiver
    anywhere on the margin's square (its corners too) still hears every cell in range."""
    corner = cells.area(16.01, 16.01, 8.0, 1.0, 8.0)
    assert len(cells.square(16.01, 16.01, 9.0, 8.0)) == 16 and len(corner.cells) == 12
    assert (0, 0) not in corner.cells and (1, 1) in corner.cells
    assert len(cells.area(12.0, 12.0, 8.0, 1.0, 8.0).cells) == 9
    for dx in (-1.0, 0.0, 1.0):
        for dy in (-1.0, 0.0, 1.0):
            assert cells.covers(corner, 16.01 + dx, 16.01 + dy, 8.0)


def test_a_range_of_many_cells_is_every_cell_without_building_them():
    """``fleet impair --range-m 1e6`` with 8 m cells: an area of every cell (None), at once,
    instead of a set of 6e10 cells (the robots filled their memory building it)."""
    a = cells.area(3.0, -4.0, 1e6, 4.0, 8.0)
    assert a.cells is None and cells.covers(a, 1e5, 1e5, 8.0)
    edge = cells.area(0.5, 0.5, 8.0 * cells.MAX_AREA_SIDE / 2 - 4.0 - 1.0, 4.0, 8.0)  # just fits
    assert edge.cells is not None and len(edge.cells) <= cells.MAX_AREA_SIDE**2
    assert cells.follow(a, 3.0, -4.0, 8.0, 4.0, 8.0).cells == cells.area(3.0, -4.0, 8.0, 4.0, 8.0).cells  # and back


@given(coord, coord, radio_range, margin, cell_size, st.lists(st.tuples(st.floats(-1, 1), st.floats(-1, 1)), max_size=60))
def test_follow_keeps_the_next_position_covered(x, y, r, mg, c, steps):
    """A receiver moving at most margin/2 per tick is covered, at its next position, by the
    area :func:`fleet.sim.cells.follow` chose at the current one (the area in force one tick on)."""
    a = cells.follow(None, x, y, r, mg, c)
    for dx, dy in steps:
        x, y = x + 0.5 * mg * dx, y + 0.5 * mg * dy
        assert cells.covers(a, x, y, c)
        a = cells.follow(a, x, y, r, mg, c)
        assert max(abs(x - a.anchor_x), abs(y - a.anchor_y)) <= 0.5 * mg


def test_hysteresis_a_robot_dithering_on_a_cell_boundary_keeps_its_area():
    c, r, mg = 8.0, 8.0, 1.0
    a0 = cells.follow(None, 16.0, 3.0, r, mg, c)  # on the boundary between cells 1 and 2
    a = a0
    for k in range(200):
        a = cells.follow(a, 16.0 + 0.45 * math.sin(0.7 * k), 3.0, r, mg, c)  # |dx| < margin / 2
    assert a is a0
    a = cells.follow(a, 16.6, 3.0, r, mg, c)  # beyond margin / 2: a new anchor
    assert a is not a0 and a.anchor_x == 16.6
    assert cells.follow(a, 16.6, 3.0, 9.0, mg, c).range_m == 9.0  # a new range: a new area


@given(st.integers(-cells.CELL_LIMIT, cells.CELL_LIMIT), st.integers(-cells.CELL_LIMIT, cells.CELL_LIMIT))
def test_cell_id_and_chunk_round_trip(i, j):
    assert cells.cell_from_id(cells.cell_id((i, j))) == (i, j)
    assert cells.cell_id((i, j)) >= 0
    assert cells.parse_chunk(cells.chunk((i, j))) == (i, j)


@pytest.mark.parametrize("text", ["", "3", "3_", "_3", "a_b", "03_1", "+3_1", "3_1_2", "1_-0", "99999_0", "3 _1"])
def test_malformed_chunks_are_refused(text):
    with pytest.raises(ValueError):
        cells.parse_chunk(text)


def test_far_away_positions_clip_to_the_edge_cells():
    assert cells.cell_of(1e12, -1e12, 1.0) == (cells.CELL_LIMIT, -cells.CELL_LIMIT)
    # a quotient past a float's range (a huge coordinate, a cell under 1 m) is clipped too: the
    # cell of a received message's place is computed on every sample's path
    assert cells.cell_of(1e308, -1e308, 0.5) == (cells.CELL_LIMIT, -cells.CELL_LIMIT)
    assert cells.cell_of(cells.CELL_LIMIT * 0.5 + 0.25, -cells.CELL_LIMIT * 0.5 - 0.25, 0.5) == (
        cells.CELL_LIMIT,
        -cells.CELL_LIMIT,
    )


def test_spatial_keys():
    assert keys.is_spatial(keys.ROBOT_SIM) and keys.is_spatial("robot/3/sim")
    assert not keys.is_spatial(keys.ROBOT_TRUTH) and not keys.is_spatial("robot/3/sim/1_2")
    assert keys.data_key("r", "robot/3/sim", (1, -2)) == "fleet/r/robot/3/sim/1_-2"
    assert keys.data_key("r", "robot/3/sim") == "fleet/r/robot/3/sim"
    assert keys.subscriber_key("r", keys.ROBOT_SIM, (1, -2)) == "fleet/r/robot/*/sim/1_-2"
    assert keys.subscriber_key("r", keys.ROBOT_SIM) == "fleet/r/robot/*/sim/**"  # every cell, or none
    assert keys.subscriber_key("r", keys.TARGET) == "fleet/r/target/state"
    assert keys.split_key("r", "fleet/r/robot/3/sim/1_-2") == ("robot/3/sim", (1, -2))
    assert keys.split_key("r", "fleet/r/robot/3/sim") == ("robot/3/sim", None)
    assert keys.split_key("r", "fleet/r/robot/3/truth") == ("robot/3/truth", None)
    with pytest.raises(ValueError):
        keys.split_key("r", "fleet/r/robot/3/sim/x")
    with pytest.raises(KeyError):
        keys.split_key("r", "fleet/other/robot/3/sim/1_2")


def test_only_spatial_topics_carry_a_place():
    assert m.SimState.PLACE == ("emu_x", "emu_y")
    with pytest.raises(TypeError, match="PLACE"):

        @m.register
        @dataclass(frozen=True)
        class Unplaced:  # a spatial topic without a place
            TYPE: ClassVar[int] = 200
            TOPIC: ClassVar[str] = keys.SIM
            robot_id: int


@pytest.mark.parametrize("cell_m, margin_m", [(8.0, 1.0), (2.0, 0.5)])
def test_cells_change_what_is_transported_not_what_is_heard_in_range(cell_m, margin_m):
    """ch4-flock-30, 20 % loss and 50 ms latency: with cells (the scenario's 8 m, and small
    2 m cells that robots cross all the time) the trajectory is bit-identical to a run in which
    every robot hears every robot, while far fewer simulator states reach each receiver."""
    s = load("ch4-flock-30").replace(run={"duration_s": 8.0}, radio={"loss": 0.2, "latency_ms": 50.0})
    seed = s.run.seed
    every, _ = inproc.run(s.replace(radio={"cell_m": 0.0}), seed)
    spatial, _ = inproc.run(s.replace(radio={"cell_m": cell_m, "cell_margin_m": margin_m}), seed)
    assert spatial.sha256() == every.sha256()
    heard = lambda rec: sum(st.heard for st in rec.stats.values())  # noqa: E731
    in_range = lambda rec: sum(st.delivered + st.dropped_loss for st in rec.stats.values())  # noqa: E731
    assert in_range(spatial) == in_range(every) > 0
    assert heard(spatial) < 0.8 * heard(every)
