"""The lattice as the agents use it (xy order, from bounds) and disc masks."""

from __future__ import annotations

import numpy as np
import pytest

from agents.mapping.discs import disc_mask
from commcp_runtime.grid import GridSpec


def test_from_bounds_covers_bounds_exactly() -> None:
    spec = GridSpec.from_bounds(0.0, 0.0, 10.0, 4.0, cell=0.1)
    assert spec.shape_xy == (100, 40)
    with_margin = GridSpec.from_bounds(0.0, 0.0, 10.0, 4.0, cell=0.1, margin=0.5)
    assert with_margin.shape_xy == (110, 50)
    assert with_margin.x0 == pytest.approx(-0.5)


def test_world_cell_round_trip() -> None:
    spec = GridSpec.from_bounds(-2.0, 1.0, 3.0, 6.0, cell=0.1)
    pts = np.array([[-1.96, 1.04], [0.0, 3.0], [2.99, 5.99]])
    cells = spec.cells_xy(pts)
    assert spec.in_bounds_xy(cells).all()
    np.testing.assert_allclose(spec.centres_xy(cells), pts, atol=0.05 + 1e-9)
    assert not spec.in_bounds_xy(spec.cells_xy(np.array([[3.01, 2.0]]))).any()
    assert spec.index_xy(100.0, -100.0) == (spec.nx - 1, 0)


def test_disc_mask_area() -> None:
    spec = GridSpec.from_bounds(0.0, 0.0, 10.0, 10.0, cell=0.1)
    mask = disc_mask(spec, 5.0, 5.0, 1.0)
    assert mask.sum() * 0.01 == pytest.approx(np.pi, rel=0.05)
    assert mask[spec.index_xy(5.0, 5.0)] and not mask[spec.index_xy(6.2, 5.0)]
