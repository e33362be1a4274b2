"""The 2D cell lattice every floor-plan map of one agent shares.

Arrays on a :class:`GridSpec` are indexed ``[ix, iy]`` (x first, then y), so ``grid[i, j]``
is the cell whose lower corner is ``origin + (i, j) * voxel``. Cell centres are what the
world-side conversions return.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

IntArray = NDArray[np.int64]
FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


@dataclass(frozen=True)
class GridSpec:
    """Origin (world x, y of the lower corner of cell (0, 0)), cell size and shape."""

    origin_x: float
    origin_y: float
    voxel: float
    nx: int
    ny: int

    @classmethod
    def from_bounds(
        cls,
        xmin: float,
        ymin: float,
        xmax: float,
        ymax: float,
        voxel: float = 0.1,
        margin: float = 0.0,
    ) -> GridSpec:
        """Smallest grid covering the bounds (plus ``margin`` on every side)."""
        if voxel <= 0:
            raise ValueError(f"voxel must be positive, got {voxel}")
        if xmax <= xmin or ymax <= ymin:
            raise ValueError(f"empty bounds ({xmin}, {ymin}, {xmax}, {ymax})")
        x0, y0 = xmin - margin, ymin - margin
        # The small epsilon keeps bounds that are exact multiples of the voxel from
        # gaining a spurious extra row through floating-point error.
        nx = max(1, math.ceil((xmax + margin - x0) / voxel - 1e-9))
        ny = max(1, math.ceil((ymax + margin - y0) / voxel - 1e-9))
        return cls(x0, y0, voxel, nx, ny)

    @property
    def shape(self) -> tuple[int, int]:
        return (self.nx, self.ny)

    def zeros_bool(self) -> BoolArray:
        return np.zeros(self.shape, dtype=bool)

    def zeros_float(self) -> FloatArray:
        return np.zeros(self.shape, dtype=np.float64)

    def world_to_cell(self, xy: FloatArray) -> IntArray:
        """Cell indices (N x 2) of world points (N x 2, or N x 3 with z ignored); may be
        out of bounds, see :meth:`in_bounds`."""
        pts = np.asarray(xy, dtype=np.float64)
        ij = np.floor((pts[..., :2] - (self.origin_x, self.origin_y)) / self.voxel)
        return ij.astype(np.int64)

    def cell_to_world(self, ij: IntArray) -> FloatArray:
        """World x, y of cell centres (N x 2)."""
        cells = np.asarray(ij, dtype=np.float64)
        return (cells + 0.5) * self.voxel + (self.origin_x, self.origin_y)

    def in_bounds(self, ij: IntArray) -> BoolArray:
        cells = np.asarray(ij)
        return (cells[..., 0] >= 0) & (cells[..., 0] < self.nx) & (cells[..., 1] >= 0) & (cells[..., 1] < self.ny)

    def cell_of(self, x: float, y: float) -> tuple[int, int]:
        """Cell of one world point, clipped into the grid."""
        i = math.floor((x - self.origin_x) / self.voxel)
        j = math.floor((y - self.origin_y) / self.voxel)
        return (min(max(i, 0), self.nx - 1), min(max(j, 0), self.ny - 1))

    def flat_index(self, ij: IntArray) -> IntArray:
        """Row-major flat index of in-bounds cells (for ``np.bincount``)."""
        cells = np.asarray(ij, dtype=np.int64)
        return cells[..., 0] * self.ny + cells[..., 1]

    def cells(self, radius_m: float) -> int:
        """A length in metres as a whole number of cells (at least 1 for positive lengths)."""
        if radius_m <= 0:
            return 0
        return max(1, round(radius_m / self.voxel))


def disc_mask(spec: GridSpec, x: float, y: float, radius_m: float) -> BoolArray:
    """Cells whose centres lie within ``radius_m`` of (x, y)."""
    mask = spec.zeros_bool()
    sl, (cx, cy) = disc_window(spec, x, y, radius_m)
    mask[sl] = (cx[:, None] - x) ** 2 + (cy[None, :] - y) ** 2 <= radius_m**2
    return mask


def disc_window(
    spec: GridSpec, x: float, y: float, radius_m: float
) -> tuple[tuple[slice, slice], tuple[FloatArray, FloatArray]]:
    """The bounding window of a disc (clipped to the grid) and its cell-centre
    coordinates along x and y, so callers touch only that window."""
    r = radius_m + spec.voxel
    i0, j0 = spec.cell_of(x - r, y - r)
    i1, j1 = spec.cell_of(x + r, y + r)
    cx = np.asarray(spec.origin_x + (np.arange(i0, i1 + 1) + 0.5) * spec.voxel, dtype=np.float64)
    cy = np.asarray(spec.origin_y + (np.arange(j0, j1 + 1) + 0.5) * spec.voxel, dtype=np.float64)
    return (slice(i0, i1 + 1), slice(j0, j1 + 1)), (cx, cy)
