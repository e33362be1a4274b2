"""Frontier detection on the floor-plan grids (EUC's rule, REFERENCE §2).

Readings of EUC's wording, where it leaves room:

* A frontier cell is an *explored* island cell with 3 or 4 unexplored cells among its 8
  neighbours (the centre cell does not count). Along a straight explored / unexplored
  edge the explored-side cells have exactly 3, along a 45° edge 3 or 4; cells deeper in
  unexplored space have 5 or more, so the rule picks the explored side of the boundary.
  "Unexplored" is :meth:`FloorGrids.unexplored` (not explored and not known occupied);
  cells outside the grid count as explored (nothing to reach there).
* Clustering: EUC runs DBSCAN (eps 1 voxel, min 2) when there are more than 10 frontier
  cells, and otherwise takes every cell as a frontier. Here the clusters are the chains
  of cells at most √5 cells apart with at least 2 cells, i.e. DBSCAN with eps = √5 cells
  (see agents/mapping/frontiers.py for why not √2). With eps
  exactly 1 cell a 45° frontier line (whose cells touch only diagonally) would fall apart
  into noise. Components of one cell are noise, dropped.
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
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components

from commcp_runtime.grid import BoolArray, FloatArray, GridSpec


@dataclass(frozen=True)
class FrontierParams:
    min_unexplored: int = 3
    max_unexplored: int = 4
    cluster_when_more_than: int = 10
    min_cluster_cells: int = 2
    cluster_reach2: int = 5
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


def frontier_mask(island: BoolArray, explored: BoolArray, unexplored: BoolArray, params: FrontierParams) -> BoolArray:
    """Cells that are explored island cells with 3-4 unexplored 8-neighbours."""
    src = unexplored.astype(np.float64)
    box = _separable(src, np.ones(3), np.ones(3))  # 3x3 sums, separably: cheaper
    counts = np.rint(box - src)
    in_range = (counts >= params.min_unexplored) & (counts <= params.max_unexplored)
    return np.asarray(island & explored & in_range, dtype=bool)


def cluster_cells(mask: BoolArray, params: FrontierParams) -> list[np.ndarray]:
    """Frontier clusters as arrays of cells (K x 2), ordered by their first cell."""
    cells = np.argwhere(mask)
    if len(cells) <= params.cluster_when_more_than:
        return [c[None, :] for c in cells]
    # Cells at most sqrt(cluster_reach2) apart are linked: all pairwise squared distances.
    d2 = ((cells[:, None, :] - cells[None, :, :]) ** 2).sum(axis=2)
    _, labels = connected_components(csr_matrix(d2 <= params.cluster_reach2), directed=False)
    _, first = np.unique(labels, return_index=True)  # number components by their first cell
    rank = np.empty(len(first), dtype=np.int64)
    rank[np.argsort(first)] = np.arange(len(first))
    # argwhere walks the grid in row-major order, so a stable sort by label groups the
    # cells without one full-grid pass per label.
    lab = rank[labels]
    order = np.argsort(lab, kind="stable")
    _, starts = np.unique(lab[order], return_index=True)
    groups = np.split(cells[order], starts[1:])
    return [g for g in groups if len(g) >= params.min_cluster_cells]


def normal_field(unexplored: BoolArray, radius: int) -> tuple[FloatArray, FloatArray]:
    """Per cell, the summed offsets (x, y) to unexplored cells within a square window."""
    offsets = np.arange(-radius, radius + 1, dtype=np.float64)
    ones = np.ones_like(offsets)
    src = unexplored.astype(np.float64)
    return _separable(src, offsets, ones), _separable(src, ones, offsets)


def _separable(src: FloatArray, along_x: FloatArray, along_y: FloatArray) -> FloatArray:
    """Correlation with the outer product kernel ``along_x ⊗ along_y`` (zero borders)."""
    tmp = ndimage.correlate1d(src, along_x, axis=0, mode="constant", cval=0.0)
    return np.asarray(ndimage.correlate1d(tmp, along_y, axis=1, mode="constant", cval=0.0))


def backoff_viewpoints(
    spec: GridSpec, island: BoolArray, points: FloatArray, normals: FloatArray, max_m: float
) -> FloatArray:
    """For each point (F x 2), walk one cell at a time against its normal while on the
    island, up to ``max_m``; the last island cell centre reached (the point itself when
    the first step already leaves the island)."""
    n = spec.whole_cells(max_m)
    steps = np.arange(1, n + 1, dtype=np.float64) * spec.cell
    walk = points[:, None, :] - normals[:, None, :] * steps[None, :, None]  # F x n x 2
    cells = spec.cells_xy(walk)
    inside = spec.in_bounds_xy(cells)
    safe = np.where(inside[..., None], cells, 0)
    ok = inside & island[safe[..., 0], safe[..., 1]]
    reached = np.cumprod(ok, axis=1).sum(axis=1)  # steps before the first failure
    out = points.copy()
    moved = reached > 0
    last = cells[np.nonzero(moved)[0], reached[moved] - 1]
    out[moved] = spec.centres_xy(last)
    return out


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
    reps = np.array([_representative(c) for c in clusters])
    points = spec.centres_xy(reps)
    normals = np.array(
        [
            _unit(np.array([gx[c[:, 0], c[:, 1]].sum(), gy[c[:, 0], c[:, 1]].sum()]), pt - robot)
            for c, pt in zip(clusters, points, strict=True)
        ]
    )
    views = backoff_viewpoints(spec, island, points, normals, p.backoff_m)
    return [
        Frontier(
            (int(r[0]), int(r[1])),
            (float(pt[0]), float(pt[1])),
            (float(nv[0]), float(nv[1])),
            len(c),
            (float(v[0]), float(v[1])),
        )
        for c, r, pt, nv, v in zip(clusters, reps, points, normals, views, strict=True)
    ]


def _representative(cells: np.ndarray) -> np.ndarray:
    """The cluster cell nearest the cluster mean."""
    mean = cells.mean(axis=0)
    return np.asarray(cells[int(np.argmin(((cells - mean) ** 2).sum(axis=1)))])


def heading_to(src: tuple[float, float], dst: tuple[float, float], default: float) -> float:
    """Yaw facing from ``src`` to ``dst`` (``default`` when they coincide)."""
    dx, dy = dst[0] - src[0], dst[1] - src[1]
    if math.hypot(dx, dy) < 1e-9:
        return default
    return math.atan2(dy, dx)
