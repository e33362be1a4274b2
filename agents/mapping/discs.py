"""Disc masks on the agents' floor-plan lattice.

Every map of one agent is an xy-order array (``grid[ix, iy]``) on one
:class:`~commcp_runtime.grid.GridSpec`.
"""

from __future__ import annotations

import numpy as np

from commcp_runtime.grid import BoolArray, FloatArray, GridSpec


def disc_mask(spec: GridSpec, x: float, y: float, radius_m: float) -> BoolArray:
    """Cells whose centres lie within ``radius_m`` of (x, y)."""
    mask = spec.zeros_xy(np.bool_)
    sl, (cx, cy) = disc_window(spec, x, y, radius_m)
    mask[sl] = (cx[:, None] - x) ** 2 + (cy[None, :] - y) ** 2 <= radius_m**2
    return mask


def disc_window(
    spec: GridSpec, x: float, y: float, radius_m: float
) -> tuple[tuple[slice, slice], tuple[FloatArray, FloatArray]]:
    """The bounding window of a disc (clipped to the grid) and its cell-centre
    coordinates along x and y, so callers touch only that window."""
    r = radius_m + spec.cell
    i0, j0 = spec.index_xy(x - r, y - r)
    i1, j1 = spec.index_xy(x + r, y + r)
    cx = spec.x_centres(i0, i1 + 1)
    cy = spec.y_centres(j0, j1 + 1)
    return (slice(i0, i1 + 1), slice(j0, j1 + 1)), (cx, cy)
