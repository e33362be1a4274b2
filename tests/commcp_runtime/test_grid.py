"""The floor-plan lattice: constructors, both index orders, round trips and edges."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from commcp_runtime.grid import GridSpec

# Binary-exact numbers, so edges fall exactly where the arithmetic says.
SPEC = GridSpec(x0=-1.0, y0=2.0, cell=0.5, nx=6, ny=4)  # x in [-1, 2), y in [2, 4)


def test_covering_grows_by_the_margin_and_rounds_up() -> None:
    spec = GridSpec.covering((0.0, 0.0, 10.0, 4.0), 0.1, margin=0.1)
    assert (spec.x0, spec.y0, spec.cell) == (-0.1, -0.1, 0.1)
    assert (spec.nx, spec.ny) == (102, 42)
    assert GridSpec.covering((0.0, 0.0, 1.05, 1.0), 0.1).shape_xy == (11, 10)
    # A span a hair over a whole number of cells (within the tolerance) gains no cell.
    assert GridSpec.covering((0.0, 0.0, 1.0 + 1e-8, 1.0), 0.1).nx == 10


def test_from_bounds_validates_and_keeps_at_least_one_cell() -> None:
    assert GridSpec.from_bounds(0.0, 0.0, 10.0, 4.0).shape_xy == (100, 40)
    assert GridSpec.from_bounds(0.0, 0.0, 10.0, 4.0, cell=0.1, margin=0.5).shape_xy == (110, 50)
    assert GridSpec.from_bounds(0.0, 0.0, 1e-12, 1e-12, cell=1.0).shape_xy == (1, 1)
    # The tighter tolerance: 1e-8 over ten cells is an eleventh cell here.
    assert GridSpec.from_bounds(0.0, 0.0, 1.0 + 1e-8, 1.0).nx == 11
    with pytest.raises(ValueError, match="cell size"):
        GridSpec.from_bounds(0.0, 0.0, 1.0, 1.0, cell=0.0)
    with pytest.raises(ValueError, match="empty bounds"):
        GridSpec.from_bounds(0.0, 0.0, 0.0, 1.0)


def test_shapes_of_the_two_orders() -> None:
    assert SPEC.shape_xy == (6, 4) and SPEC.shape_rc == (4, 6)
    assert (SPEC.rows, SPEC.cols) == (SPEC.ny, SPEC.nx)
    xy, rc = SPEC.zeros_xy(np.bool_), SPEC.zeros_rc(np.float64)
    assert xy.shape == (6, 4) and xy.dtype == np.bool_ and not xy.any()
    assert rc.shape == (4, 6) and rc.dtype == np.float64


def test_scalar_index_orders_are_swapped() -> None:
    for x, y in [(-0.9, 2.1), (0.25, 3.0), (1.99, 3.99), (0.0, 2.5)]:
        ix, iy = SPEC.index_xy(x, y)
        assert SPEC.index_rc(x, y) == (iy, ix)
    assert SPEC.index_xy(0.25, 3.0) == (2, 2)
    assert SPEC.index_xy(0.75, 2.25) == (3, 0)
    assert SPEC.index_rc(0.75, 2.25) == (0, 3)


def test_scalar_indices_clip_at_every_edge() -> None:
    assert SPEC.index_xy(-1.0, 2.0) == (0, 0)  # lower edges belong to the first cell
    assert SPEC.index_xy(2.0, 4.0) == (5, 3)  # upper edges: the next cell, clipped back
    assert SPEC.index_xy(-100.0, 100.0) == (0, 3)
    assert SPEC.index_rc(100.0, -100.0) == (0, 5)


def test_centre_round_trips_in_both_orders() -> None:
    for ix, iy in itertools.product(range(SPEC.nx), range(SPEC.ny)):
        x, y = SPEC.centre_xy(ix, iy)
        assert (x, y) == (-1.0 + (ix + 0.5) * 0.5, 2.0 + (iy + 0.5) * 0.5)
        assert SPEC.index_xy(x, y) == (ix, iy)
        assert SPEC.centre_rc(iy, ix) == (x, y)
        assert SPEC.index_rc(x, y) == (iy, ix)


def test_vectorised_cells_match_the_scalar_ones_and_do_not_clip() -> None:
    rng = np.random.default_rng(0)
    pts = rng.uniform((-2.0, 1.0), (3.0, 5.0), size=(200, 2))
    cells = SPEC.cells_xy(pts)
    assert cells.dtype == np.int64
    np.testing.assert_array_equal(cells[:, 0], np.floor((pts[:, 0] - SPEC.x0) / SPEC.cell))
    np.testing.assert_array_equal(SPEC.cells_rc(pts), cells[:, ::-1])
    inside = SPEC.in_bounds_xy(cells)
    np.testing.assert_array_equal(SPEC.in_bounds_rc(cells[:, ::-1]), inside)
    assert inside.any() and not inside.all()
    for (x, y), (ix, iy), ok in zip(pts, cells, inside, strict=True):
        assert ok == SPEC.contains(x, y)
        if ok:
            assert SPEC.index_xy(x, y) == (ix, iy)
    assert SPEC.cells_xy(np.array([[0.1, 2.6, 9.0]])).tolist() == [[2, 1]]  # z ignored


def test_bounds_edges() -> None:
    edges = np.array([[-1.0, 2.0], [2.0, 3.0], [0.0, 4.0], [-1.0 - 1e-9, 3.0], [1.99, 3.99]])
    np.testing.assert_array_equal(SPEC.in_bounds_xy(SPEC.cells_xy(edges)), [True, False, False, False, True])
    assert [SPEC.contains(x, y) for x, y in edges] == [True, False, False, False, True]


def test_centres_round_trip_vectorised() -> None:
    cells = np.argwhere(np.ones(SPEC.shape_xy, dtype=bool))
    centres = SPEC.centres_xy(cells)
    np.testing.assert_array_equal(SPEC.cells_xy(centres), cells)
    xs, ys = SPEC.centres()
    np.testing.assert_array_equal(centres[:, 0], xs[cells[:, 0]])
    np.testing.assert_array_equal(centres[:, 1], ys[cells[:, 1]])


def test_sub_range_centres_are_those_of_the_whole_lattice() -> None:
    spec = GridSpec.from_bounds(-3.7, 0.3, 8.1, 5.9, cell=0.1, margin=0.5)
    xs, ys = spec.centres()
    assert len(xs) == spec.nx and len(ys) == spec.ny
    np.testing.assert_array_equal(spec.x_centres(7, 19), xs[7:19])
    np.testing.assert_array_equal(spec.y_centres(3, 4), ys[3:4])
    # Bit for bit the integer-index formula.
    np.testing.assert_array_equal(spec.x_centres(7, 19), spec.x0 + (np.arange(7, 19) + 0.5) * spec.cell)


def test_flat_indices_follow_an_xy_array() -> None:
    values = np.arange(SPEC.nx * SPEC.ny).reshape(SPEC.shape_xy)
    cells = np.array([[0, 0], [5, 3], [2, 1]])
    flat = SPEC.flat_xy(cells)
    np.testing.assert_array_equal(values.reshape(-1)[flat], values[cells[:, 0], cells[:, 1]])
    np.testing.assert_array_equal(SPEC.unflat_xy(flat), cells)


def test_whole_cells() -> None:
    assert [SPEC.whole_cells(m) for m in (0.0, -1.0, 0.1, 0.75, 1.0, 1.3)] == [0, 0, 1, 2, 2, 3]
