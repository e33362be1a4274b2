"""Frontier detection on the floor-plan grids (EUC's rule, REFERENCE §2).

Readings of EUC's wording, where it leaves room:

* A frontier cell is an *explored* island cell with 3 or 4 unexplored cells among its 8
  neighbours (the centre cell does not count). Along a straight explored / unexplored
  edge the explored-side cells have exactly 3, along a 45° edge 3 or 4; cells deeper in
  unexplored space have 5 or more, so the rule picks the explored side of the boundary.
  "Unexplored" is :meth:`FloorGrids.unexplored` (not explored and not known occupied);
  cells outside the grid count as explored (nothing to reach there).
* Clustering: EUC runs DBSCAN (eps 1 voxel, min 2) when there are more than 10 frontier
  cells, and otherwise takes every cell as a frontier. Here the clusters are the
  8-connected components with at least 2 cells, i.e. DBSCAN with eps = √2 cells. With eps
  exactly 1 cell a 45° frontier line (whose cells touch only diagonally) would fall apart
  into noise; 8-connectivity keeps it whole. Components of one cell are noise, dropped.
* The representative point is the cluster cell nearest the cluster mean.
* The normal points from explored to unexplored space: the sum, over the cluster, of the
  offsets to unexplored cells within ``normal_radius_cells``.
* The viewpoint backs off from the representative along the negative normal, one cell at
  a time, up to ``backoff_m`` while it stays on the island.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from commcp_runtime.mapping.grid import BoolArray, FloatArray, GridSpec

_EIGHT_CONNECTED = np.ones((3, 3), dtype=bool)


@dataclass(frozen=True)
class FrontierParams:
    min_unexplored: int = 3
    max_unexplored: int = 4
    cluster_when_more_than: int = 10
    min_cluster_cells: int = 2
    normal_radius_cells: int = 3
    backoff_m: float = 1.5


@dataclass(frozen=True)
class Frontier:
    """One frontier: its representative cell and world point, its unit normal (explored
    → unexplored), the number of frontier cells it stands for and its viewpoint."""

    cell: tuple[int, int]
    xy: tuple[float, float]
    normal: tuple[float, float]
    size: int
    viewpoint: tuple[float, float]


def frontier_mask(
    island: BoolArray, explored: BoolArray, unexplored: BoolArray, params: FrontierParams
) -> BoolArray:
    """Cells that are explored island cells with 3-4 unexplored 8-neighbours."""
    kernel = np.ones((3, 3))
    kernel[1, 1] = 0.0
    counts = ndimage.correlate(unexplored.astype(np.float64), kernel, mode="constant", cval=0.0)
    counts = np.rint(counts)
    in_range = (counts >= params.min_unexplored) & (counts <= params.max_unexplored)
    return np.asarray(island & explored & in_range, dtype=bool)


def cluster_cells(mask: BoolArray, params: FrontierParams) -> list[np.ndarray]:
    """Frontier clusters as arrays of cells (K x 2), ordered by their first cell."""
    cells = np.argwhere(mask)
    if len(cells) <= params.cluster_when_more_than:
        return [c[None, :] for c in cells]
    labels, n = ndimage.label(mask, structure=_EIGHT_CONNECTED)
    groups = [np.argwhere(labels == lab) for lab in range(1, n + 1)]
    return [g for g in groups if len(g) >= params.min_cluster_cells]


def normal_field(unexplored: BoolArray, radius: int) -> tuple[FloatArray, FloatArray]:
    """Per cell, the summed offsets (x, y) to unexplored cells within a square window."""
    offsets = np.arange(-radius, radius + 1, dtype=np.float64)
    kx = np.repeat(offsets[:, None], 2 * radius + 1, axis=1)
    src = unexplored.astype(np.float64)
    gx = ndimage.correlate(src, kx, mode="constant", cval=0.0)
    gy = ndimage.correlate(src, kx.T, mode="constant", cval=0.0)
    return gx, gy


def backoff_viewpoint(
    spec: GridSpec, island: BoolArray, cell: tuple[int, int], normal: FloatArray, max_m: float
) -> tuple[float, float]:
    """Walk from ``cell`` against ``normal`` while on the island; the last island point."""
    start = spec.cell_to_world(np.array(cell))
    best = start
    for step in range(1, spec.cells(max_m) + 1):
        p = start - normal * step * spec.voxel
        ij = spec.world_to_cell(p)
        if not (spec.in_bounds(ij) and island[ij[0], ij[1]]):
            break
        best = spec.cell_to_world(ij)
    return (float(best[0]), float(best[1]))


def _unit(v: FloatArray, fallback: FloatArray) -> FloatArray:
    n = float(np.linalg.norm(v))
    if n > 1e-9:
        return v / n
    nf = float(np.linalg.norm(fallback))
    return fallback / nf if nf > 1e-9 else np.array([1.0, 0.0])


def detect_frontiers(
    spec: GridSpec,
    island: BoolArray,
    explored: BoolArray,
    unexplored: BoolArray,
    robot_xy: tuple[float, float],
    params: FrontierParams | None = None,
) -> list[Frontier]:
    """All frontiers of the current map, in a deterministic order."""
    p = params or FrontierParams()
    clusters = cluster_cells(frontier_mask(island, explored, unexplored, p), p)
    if not clusters:
        return []
    gx, gy = normal_field(unexplored, p.normal_radius_cells)
    robot = np.asarray(robot_xy, dtype=np.float64)
    out = []
    for cells in clusters:
        mean = cells.mean(axis=0)
        rep = cells[int(np.argmin(((cells - mean) ** 2).sum(axis=1)))]
        xy = spec.cell_to_world(rep)
        summed = np.array([gx[cells[:, 0], cells[:, 1]].sum(), gy[cells[:, 0], cells[:, 1]].sum()])
        normal = _unit(summed, xy - robot)
        cell = (int(rep[0]), int(rep[1]))
        view = backoff_viewpoint(spec, island, cell, normal, p.backoff_m)
        out.append(
            Frontier(
                cell,
                (float(xy[0]), float(xy[1])),
                (float(normal[0]), float(normal[1])),
                len(cells),
                view,
            )
        )
    return out


def heading_to(src: tuple[float, float], dst: tuple[float, float], default: float) -> float:
    """Yaw facing from ``src`` to ``dst`` (``default`` when they coincide)."""
    dx, dy = dst[0] - src[0], dst[1] - src[1]
    if math.hypot(dx, dy) < 1e-9:
        return default
    return math.atan2(dy, dx)
