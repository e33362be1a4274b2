"""Frontier detection on the floor-plan grids (EUC's rule, REFERENCE §2).

Readings of EUC's wording, where it leaves room:

* A frontier cell is an *explored* island cell with 3 or 4 unexplored cells among its 8
  neighbours (the centre cell does not count). Along a straight explored / unexplored
  edge the explored-side cells have exactly 3, along a 45° edge 3 or 4; cells deeper in
  unexplored space have 5 or more, so the rule picks the explored side of the boundary.
  "Unexplored" is :meth:`FloorGrids.unexplored` (not explored and not known occupied);
  cells outside the grid count as explored (nothing to reach there).
* Clustering: EUC runs DBSCAN (eps 1 voxel, min 2) when there are more than 10 frontier
  cells, and otherwise takes every cell as a frontier. Here the clusters are the chains of
  cells at most √5 cells apart (``cluster_reach2`` = 5: offsets such as (2, 1)) with at
  least 2 cells, i.e. DBSCAN with eps = √5 cells. With eps 1 cell a 45° frontier line
  (whose cells touch only diagonally) falls apart into noise; with eps √2 (8-connectivity)
  so does a straight edge at most other angles: along it the cells with 3-4 unexplored
  neighbours alternate with cells that have 2, so they lie up to √5 cells apart. Measured
  on an 8 m straight edge at 181 angles (0-90° in 0.5° steps): with √2 it is one frontier
  at 3 angles, up to 26 pieces elsewhere, 16 % of its cells dropped as lone noise on
  average and all of them at 2 angles; with √5 it is one frontier at every angle, no cell
  dropped. The edges of the camera's explored wedge are such lines.
  Components of one cell are noise, dropped.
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
from numpy.typing import NDArray
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from commcp_runtime.grid import BoolArray, FloatArray, GridSpec


@dataclass(frozen=True)
class FrontierParams:
    min_unexplored: int = 3
    max_unexplored: int = 4
    cluster_when_more_than: int = 10
    min_cluster_cells: int = 2
    cluster_reach2: int = 5  # cells at most sqrt(5) apart (squared, in cells) join a cluster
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
    counts = neighbour_counts(unexplored)
    in_range = (counts >= params.min_unexplored) & (counts <= params.max_unexplored)
    return np.asarray(island & explored & in_range, dtype=bool)


def neighbour_counts(mask: BoolArray) -> NDArray[np.uint8]:
    """Per cell, how many of its 8 neighbours are set (outside the grid: not set), as
    separable 3-sums of small integers (exact)."""
    nx, ny = mask.shape
    padded = np.zeros((nx + 2, ny + 2), dtype=np.uint8)
    padded[1:-1, 1:-1] = mask
    rows = padded[:-2] + padded[1:-1] + padded[2:]  # (nx, ny + 2)
    box = rows[:, :-2] + rows[:, 1:-1] + rows[:, 2:]
    return np.asarray(box - padded[1:-1, 1:-1], dtype=np.uint8)


@dataclass(frozen=True)
class Clusters:
    """Frontier clusters, concatenated: ``cells`` (N x 2) grouped by cluster in cluster
    order, each group in row-major order, ``sizes`` the group lengths."""

    cells: NDArray[np.int64]
    sizes: NDArray[np.int64]

    @property
    def starts(self) -> NDArray[np.int64]:
        return np.concatenate([np.zeros(1, dtype=np.int64), np.cumsum(self.sizes)[:-1]])

    @property
    def owner(self) -> NDArray[np.int64]:
        """The cluster number of each cell."""
        return np.repeat(np.arange(len(self.sizes), dtype=np.int64), self.sizes)

    def split(self) -> list[NDArray[np.int64]]:
        return np.split(self.cells, np.cumsum(self.sizes)[:-1])


def chain_labels(cells: NDArray[np.int64], reach2: int) -> NDArray[np.int64]:
    """Per cell of ``cells`` (N x 2, row-major order), its component: cells whose squared
    distance is at most ``reach2`` are linked (2: 8-connectivity). Components are numbered
    by their first cell, as ``ndimage.label`` numbers them in raster order."""
    local = cells - cells.min(axis=0)
    nx, ny = (int(v) + 1 for v in local.max(axis=0))
    index = np.full((nx, ny), -1, dtype=np.int64)
    index[local[:, 0], local[:, 1]] = np.arange(len(cells))
    src, dst = [], []
    for dx, dy in _forward_offsets(reach2):  # each pair once
        tx, ty = local[:, 0] + dx, local[:, 1] + dy
        ok = np.flatnonzero((tx < nx) & (ty >= 0) & (ty < ny))
        other = index[tx[ok], ty[ok]]
        src.append(ok[other >= 0])
        dst.append(other[other >= 0])
    a, b = np.concatenate(src), np.concatenate(dst)
    graph = coo_matrix((np.ones(len(a), dtype=np.int8), (a, b)), shape=(len(cells), len(cells)))
    _, labels = connected_components(graph, directed=False)
    _, first = np.unique(labels, return_index=True)
    rank = np.empty(len(first), dtype=np.int64)
    rank[np.argsort(first)] = np.arange(len(first))
    return np.asarray(rank[labels], dtype=np.int64)


def _forward_offsets(reach2: int) -> list[tuple[int, int]]:
    """The offsets (dx, dy) with 0 < dx² + dy² <= ``reach2`` and (dx, dy) after (0, 0) in
    row-major order (half of them: each pair of cells is linked once)."""
    r = math.isqrt(reach2)
    return [
        (dx, dy) for dx in range(r + 1) for dy in range(-r, r + 1) if (dx > 0 or dy > 0) and dx * dx + dy * dy <= reach2
    ]


def find_clusters(mask: BoolArray, params: FrontierParams) -> Clusters:
    """Frontier clusters ordered by their first cell (row-major), each cell its own
    cluster when there are at most ``cluster_when_more_than`` frontier cells."""
    cells = np.argwhere(mask)
    if len(cells) <= params.cluster_when_more_than:
        return Clusters(cells, np.ones(len(cells), dtype=np.int64))
    lab = chain_labels(cells, params.cluster_reach2)
    # argwhere walks the grid in row-major order, so a stable sort by label groups the
    # cells with each group still in row-major order.
    order = np.argsort(lab, kind="stable")
    sorted_labels = lab[order]
    bounds = np.flatnonzero(np.diff(sorted_labels)) + 1
    sizes = np.diff(np.concatenate([[0], bounds, [len(sorted_labels)]]))
    keep = sizes >= params.min_cluster_cells
    return Clusters(cells[order][np.repeat(keep, sizes)], sizes[keep].astype(np.int64))


def cluster_cells(mask: BoolArray, params: FrontierParams) -> list[NDArray[np.int64]]:
    """Frontier clusters as arrays of cells (K x 2), ordered by their first cell."""
    return find_clusters(mask, params).split()


def normal_sums(unexplored: BoolArray, cells: NDArray[np.int64], radius: int) -> tuple[FloatArray, FloatArray]:
    """Per cell (N x 2), the summed offsets (x, y) to unexplored cells within a square
    window of ``radius`` (outside the grid: not unexplored). Integer-valued, so exact."""
    nx, ny = unexplored.shape
    side = 2 * radius + 1
    padded = np.zeros((nx + 2 * radius, ny + 2 * radius), dtype=np.int64)
    padded[radius : radius + nx, radius : radius + ny] = unexplored
    offsets = np.arange(-radius, radius + 1)
    dx, dy = np.repeat(offsets, side), np.tile(offsets, side)  # the window, row-major
    stride = padded.shape[1]
    at = (cells[:, 0] * stride + cells[:, 1])[:, None] + ((dx + radius) * stride + dy + radius)[None, :]
    window = padded.reshape(-1)[at]  # N x side², one window per row
    return (window @ dx).astype(np.float64), (window @ dy).astype(np.float64)


def representatives(clusters: Clusters) -> NDArray[np.int64]:
    """Per cluster, the cell nearest the cluster mean (the first such cell on ties): what
    ``argmin(((c - c.mean(axis=0)) ** 2).sum(axis=1))`` gives for each cluster ``c``. Sums
    of cell indices are exact, so the means are the very ones ``mean`` computes."""
    cells, owner, starts = clusters.cells, clusters.owner, clusters.starts
    mean = np.add.reduceat(cells, starts, axis=0).astype(np.float64) / clusters.sizes[:, None]
    d = cells - mean[owner]
    d2 = d[:, 0] ** 2 + d[:, 1] ** 2
    best = np.flatnonzero(d2 == np.minimum.reduceat(d2, starts)[owner])
    _, first = np.unique(owner[best], return_index=True)  # the first minimum of each cluster
    return np.asarray(cells[best[first]], dtype=np.int64)


def cluster_normals(
    clusters: Clusters, unexplored: BoolArray, points: FloatArray, robot_xy: tuple[float, float], radius: int
) -> FloatArray:
    """Per cluster, the unit sum over its cells of the offsets to unexplored cells within
    ``radius``; the direction from the robot to its point when that sum is zero."""
    gx, gy = normal_sums(unexplored, clusters.cells, radius)
    starts = clusters.starts
    v = np.stack([np.add.reduceat(gx, starts), np.add.reduceat(gy, starts)], axis=1)
    norm = np.sqrt(v[:, 0] * v[:, 0] + v[:, 1] * v[:, 1])  # exact integers under the root
    out = np.empty_like(v)
    ok = norm > 1e-9
    out[ok] = v[ok] / norm[ok, None]
    robot = np.asarray(robot_xy, dtype=np.float64)
    for i in np.flatnonzero(~ok).tolist():
        out[i] = _unit(v[i], points[i] - robot)
    return out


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
    clusters = find_clusters(frontier_mask(island, explored, unexplored, p), p)
    if len(clusters.sizes) == 0:
        return []
    reps = representatives(clusters)
    points = spec.centres_xy(reps)
    normals = cluster_normals(clusters, unexplored, points, robot_xy, p.normal_radius_cells)
    views = backoff_viewpoints(spec, island, points, normals, p.backoff_m)
    rows = zip(reps.tolist(), points.tolist(), normals.tolist(), clusters.sizes.tolist(), views.tolist(), strict=True)
    return [Frontier((r[0], r[1]), (pt[0], pt[1]), (nv[0], nv[1]), n, (v[0], v[1])) for r, pt, nv, n, v in rows]


def heading_to(src: tuple[float, float], dst: tuple[float, float], default: float) -> float:
    """Yaw facing from ``src`` to ``dst`` (``default`` when they coincide)."""
    dx, dy = dst[0] - src[0], dst[1] - src[1]
    if math.hypot(dx, dy) < 1e-9:
        return default
    return math.atan2(dy, dx)
