"""The one regular 2-D lattice over the floor plan, shared by the sim host and the agents.

A :class:`GridSpec` is an origin (the world x, y of the lower corner of the first cell),
a square cell size and a shape: ``nx`` cells along x, ``ny`` cells along y. Cell
``(ix, iy)`` covers ``[x0 + ix * cell, x0 + (ix + 1) * cell)`` along x (and likewise
along y); its centre is at ``x0 + (ix + 0.5) * cell``.

Arrays laid on the lattice use one of two index orders, and every conversion says
which one it speaks:

* **xy order** (``_xy``): ``grid[ix, iy]``, shape ``(nx, ny)``, x first. The agents'
  maps use it.
* **image order** (``_rc``): ``grid[row, col]`` with ``row = iy`` and ``col = ix``,
  shape ``(ny, nx) = (rows, cols)``; rows grow with y. The sim's occupancy grids use it.

World-to-cell conversions floor ``(x - x0) / cell``; the clipped scalar forms clamp the
result into the lattice, the vectorised forms may return cells outside it (see
:meth:`GridSpec.in_bounds_xy`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TypeVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

Scalar = TypeVar("Scalar", bound=np.generic)

IntArray = NDArray[np.int64]
FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
Rect = tuple[float, float, float, float]  # xmin, ymin, xmax, ymax

# Tolerances of the two constructors: spans that are (nearly) whole multiples of the
# cell do not gain a spurious extra cell through floating-point error.
COVERING_TOLERANCE = 1e-6
BOUNDS_TOLERANCE = 1e-9


def _span_cells(lo: float, hi: float, cell: float, tolerance: float) -> int:
    """Cells of size ``cell`` from ``lo`` needed to reach ``hi`` (may be 0 or less)."""
    return math.ceil((hi - lo) / cell - tolerance)


@dataclass(frozen=True)
class GridSpec:
    """Origin ``(x0, y0)`` of the lower corner of cell (0, 0), cell size and shape."""

    x0: float
    y0: float
    cell: float
    nx: int
    ny: int

    @classmethod
    def covering(cls, rect: Rect, cell: float, margin: float = 0.0) -> GridSpec:
        """The lattice over ``rect`` grown by ``margin`` on every side (no validation;
        tolerance :data:`COVERING_TOLERANCE`)."""
        x0, y0 = rect[0] - margin, rect[1] - margin
        nx = _span_cells(x0, rect[2] + margin, cell, COVERING_TOLERANCE)
        ny = _span_cells(y0, rect[3] + margin, cell, COVERING_TOLERANCE)
        return cls(x0, y0, cell, nx, ny)

    @classmethod
    def from_bounds(
        cls,
        xmin: float,
        ymin: float,
        xmax: float,
        ymax: float,
        cell: float = 0.1,
        margin: float = 0.0,
    ) -> GridSpec:
        """Smallest lattice, at least one cell each way, covering the bounds plus
        ``margin`` on every side (tolerance :data:`BOUNDS_TOLERANCE`).

        Raises ValueError for a cell size that is not positive or empty bounds.
        """
        if cell <= 0:
            raise ValueError(f"cell size must be positive, got {cell}")
        if xmax <= xmin or ymax <= ymin:
            raise ValueError(f"empty bounds ({xmin}, {ymin}, {xmax}, {ymax})")
        x0, y0 = xmin - margin, ymin - margin
        nx = max(1, _span_cells(x0, xmax + margin, cell, BOUNDS_TOLERANCE))
        ny = max(1, _span_cells(y0, ymax + margin, cell, BOUNDS_TOLERANCE))
        return cls(x0, y0, cell, nx, ny)

    # -- shape -------------------------------------------------------------------------

    @property
    def rows(self) -> int:
        """Rows of an image-order array (cells along y)."""
        return self.ny

    @property
    def cols(self) -> int:
        """Columns of an image-order array (cells along x)."""
        return self.nx

    @property
    def shape_xy(self) -> tuple[int, int]:
        return (self.nx, self.ny)

    @property
    def shape_rc(self) -> tuple[int, int]:
        return (self.ny, self.nx)

    def zeros_xy(self, dtype: type[Scalar]) -> NDArray[Scalar]:
        """A zero array in xy order, e.g. ``zeros_xy(np.bool_)``."""
        return np.zeros(self.shape_xy, dtype=dtype)

    def zeros_rc(self, dtype: type[Scalar]) -> NDArray[Scalar]:
        """A zero array in image order."""
        return np.zeros(self.shape_rc, dtype=dtype)

    def whole_cells(self, length_m: float) -> int:
        """A length in metres as a whole number of cells (at least 1 for positive lengths)."""
        if length_m <= 0:
            return 0
        return max(1, round(length_m / self.cell))

    # -- world extent and cell centres (no index order) --------------------------------

    def contains(self, x: float, y: float) -> bool:
        """Whether the point lies on the lattice (lower edges in, upper edges out)."""
        return self.x0 <= x < self.x0 + self.nx * self.cell and self.y0 <= y < self.y0 + self.ny * self.cell

    def x_centres(self, start: int = 0, stop: int | None = None) -> FloatArray:
        """Centre x of the cells ``ix`` in ``[start, stop)`` (default: all ``nx``)."""
        ix = np.arange(start, self.nx if stop is None else stop, dtype=np.float64)
        return np.asarray(self.x0 + (ix + 0.5) * self.cell, dtype=np.float64)

    def y_centres(self, start: int = 0, stop: int | None = None) -> FloatArray:
        """Centre y of the cells ``iy`` in ``[start, stop)`` (default: all ``ny``)."""
        iy = np.arange(start, self.ny if stop is None else stop, dtype=np.float64)
        return np.asarray(self.y0 + (iy + 0.5) * self.cell, dtype=np.float64)

    def centres(self) -> tuple[FloatArray, FloatArray]:
        """Cell-centre x (one per ix, i.e. per column) and y (one per iy, i.e. per row)."""
        return self.x_centres(), self.y_centres()

    # -- xy order: (ix, iy) ------------------------------------------------------------

    def index_xy(self, x: float, y: float) -> tuple[int, int]:
        """``(ix, iy)`` of the cell holding one world point, clipped into the lattice."""
        ix = math.floor((x - self.x0) / self.cell)
        iy = math.floor((y - self.y0) / self.cell)
        return (min(max(ix, 0), self.nx - 1), min(max(iy, 0), self.ny - 1))

    def centre_xy(self, ix: int, iy: int) -> tuple[float, float]:
        """World x, y of the centre of cell ``(ix, iy)``."""
        return (self.x0 + (ix + 0.5) * self.cell, self.y0 + (iy + 0.5) * self.cell)

    def cells_xy(self, points: ArrayLike) -> IntArray:
        """``[..., (ix, iy)]`` of world points ``[..., 2]`` (or ``[..., 3]``, z ignored);
        not clipped: see :meth:`in_bounds_xy`."""
        pts = np.asarray(points, dtype=np.float64)
        ij = np.floor((pts[..., :2] - (self.x0, self.y0)) / self.cell)
        return ij.astype(np.int64)

    def centres_xy(self, cells: ArrayLike) -> FloatArray:
        """World x, y ``[..., 2]`` of the centres of cells ``[..., (ix, iy)]``."""
        ij = np.asarray(cells, dtype=np.float64)
        return np.asarray((ij + 0.5) * self.cell + (self.x0, self.y0), dtype=np.float64)

    def in_bounds_xy(self, cells: ArrayLike) -> BoolArray:
        """Per cell ``[..., (ix, iy)]``: whether it lies on the lattice."""
        ij = np.asarray(cells)
        return np.asarray((ij[..., 0] >= 0) & (ij[..., 0] < self.nx) & (ij[..., 1] >= 0) & (ij[..., 1] < self.ny))

    def flat_xy(self, cells: ArrayLike) -> IntArray:
        """Flat index ``ix * ny + iy`` of in-bounds cells ``[..., (ix, iy)]`` into a
        C-ordered xy-order array (for ``reshape(-1)`` and ``np.bincount``)."""
        ij = np.asarray(cells, dtype=np.int64)
        return np.asarray(ij[..., 0] * self.ny + ij[..., 1], dtype=np.int64)

    def unflat_xy(self, flat: ArrayLike) -> IntArray:
        """Cells ``[N, (ix, iy)]`` of flat xy-order indices (inverse of :meth:`flat_xy`)."""
        idx = np.asarray(flat, dtype=np.int64)
        return np.stack([idx // self.ny, idx % self.ny], axis=1)

    # -- image order: (row, col) = (iy, ix) --------------------------------------------

    def index_rc(self, x: float, y: float) -> tuple[int, int]:
        """``(row, col)`` of the cell holding one world point, clipped into the lattice."""
        ix, iy = self.index_xy(x, y)
        return iy, ix

    def centre_rc(self, row: int, col: int) -> tuple[float, float]:
        """World x, y of the centre of cell ``(row, col)``."""
        return self.centre_xy(col, row)

    def cells_rc(self, points: ArrayLike) -> IntArray:
        """``[..., (row, col)]`` of world points ``[..., 2]``; not clipped: see
        :meth:`in_bounds_rc`."""
        return self.cells_xy(points)[..., ::-1]

    def in_bounds_rc(self, cells: ArrayLike) -> BoolArray:
        """Per cell ``[..., (row, col)]``: whether it lies on the lattice."""
        return self.in_bounds_xy(np.asarray(cells)[..., ::-1])
