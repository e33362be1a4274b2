"""GridSpec conversions and disc masks."""

from __future__ import annotations

import numpy as np
import pytest

from agents.mapping.grid import GridSpec, disc_mask


def test_from_bounds_covers_bounds_exactly() -> None:
    spec = GridSpec.from_bounds(0.0, 0.0, 10.0, 4.0, voxel=0.1)
    assert spec.shape == (100, 40)
    with_margin = GridSpec.from_bounds(0.0, 0.0, 10.0, 4.0, voxel=0.1, margin=0.5)
    assert with_margin.shape == (110, 50)
    assert with_margin.origin_x == pytest.approx(-0.5)


def test_world_cell_round_trip() -> None:
    spec = GridSpec.from_bounds(-2.0, 1.0, 3.0, 6.0, voxel=0.1)
    pts = np.array([[-1.96, 1.04], [0.0, 3.0], [2.99, 5.99]])
    cells = spec.world_to_cell(pts)
    assert spec.in_bounds(cells).all()
    np.testing.assert_allclose(spec.cell_to_world(cells), pts, atol=0.05 + 1e-9)
    assert not spec.in_bounds(spec.world_to_cell(np.array([[3.01, 2.0]]))).any()
    assert spec.cell_of(100.0, -100.0) == (spec.nx - 1, 0)


def test_disc_mask_area() -> None:
    spec = GridSpec.from_bounds(0.0, 0.0, 10.0, 10.0, voxel=0.1)
    mask = disc_mask(spec, 5.0, 5.0, 1.0)
    assert mask.sum() * 0.01 == pytest.approx(np.pi, rel=0.05)
    assert mask[spec.cell_of(5.0, 5.0)] and not mask[spec.cell_of(6.2, 5.0)]
