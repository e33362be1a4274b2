"""Robot motion on the floor plan: an occupancy grid, shortest paths, truncated moves.

The grid (0.1 m cells) blocks walls and floor-standing objects inflated by the robot
radius and everything outside the rooms; door gaps stay open. Shortest paths are
Dijkstra on the 8-connected free cells (no corner cutting), then shortened by dropping
waypoints while the straight segment stays on free cells, so movement time reflects a
sensible path rather than grid zig-zags.

A move's cost is bounded by the move, not the grid, with results bit-identical to a
search of the whole grid: which cells a start reaches is static (the graph's connected
components, labelled once), so the cell a path heads for is known before searching; the
search from the start stops at that cell's distance (scipy's ``limit``, grown until the
cell is settled); and the path is shortened lazily, only as far as the move walks.
scipy's Dijkstra (1.17) settles cells in the total order (distance, then the larger
index first), so a limited search settles the same cells in the same order with the same
predecessors as a full one; ``tests/sim_host/test_navigation_exact.py`` checks this
against the full search on thousands of random moves.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from functools import cached_property, lru_cache
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components, dijkstra

from commcp_runtime.geometry import Pose2D, wrap_angle
from commcp_runtime.grid import GridSpec
from sim_host.world import occupancy
from sim_host.world.model import Scene

if TYPE_CHECKING:
    from sim_host.mesh_space import FreeSpace

XY = tuple[float, float]


@lru_cache(maxsize=1024)
def _unit_steps(count: int) -> NDArray[np.float64]:
    """``np.linspace(0, 1, count)``, cached: path shortening asks for the same few lengths."""
    ts = np.linspace(0.0, 1.0, count)
    ts.setflags(write=False)
    return ts


_NEIGHBOURS = ((0, 1), (1, 0), (1, 1), (1, -1))  # half of the 8-neighbourhood


@dataclass(frozen=True)
class MoveResult:
    """Where a move ended and how it got there.

    ``target`` is the point the robot headed for: the requested goal, or, when that is
    blocked or unreachable (``blocked``), the nearest reachable free cell's centre.
    ``reached``: the robot is at ``target`` (the step length did not cut the path).
    """

    pose: Pose2D
    path: tuple[XY, ...]  # from the start to the final position, inclusive
    path_length: float
    reached: bool
    blocked: bool
    target: XY


class NavGrid:
    """The navigable cells of a scene and paths across them."""

    def __init__(self, spec: GridSpec, free: NDArray[np.bool_], robot_radius: float = 0.2) -> None:
        """``free``: the navigable cells of ``spec``'s lattice (image order), already
        inflated by ``robot_radius``."""
        if free.shape != (spec.rows, spec.cols) or free.dtype != np.bool_:
            raise ValueError(f"free must be a bool {spec.rows} x {spec.cols} grid, got {free.dtype} {free.shape}")
        self.spec, self.free, self.robot_radius = spec, free, robot_radius
        self._graph = self._build_graph()
        self._components: dict[int, NDArray[np.intp]] = {}

    @classmethod
    def from_scene(cls, scene: Scene, cell: float = 0.1, robot_radius: float = 0.2) -> NavGrid:
        """A box scene's grid: inside the rooms, clear of inflated walls and floor-standing
        objects (door gaps open)."""
        spec = GridSpec.covering(scene.bounds, cell, margin=cell)
        free = occupancy.free_space(spec, [r.rect for r in scene.rooms], scene.walls, scene.objects, robot_radius)
        return cls(spec, free, robot_radius)

    @classmethod
    def from_mesh(cls, space: FreeSpace) -> NavGrid:
        """A mesh scene's grid, from the free space derived from its triangles."""
        return cls(space.spec, space.free, space.robot_radius)

    def _build_graph(self) -> csr_matrix:
        """Edges between 8-neighbouring free cells; diagonals only past two free cells."""
        free, cell = self.free, self.spec.cell
        rows, cols = free.shape
        index = np.arange(rows * cols).reshape(rows, cols)
        src, dst, weight = [], [], []
        for dr, dc in _NEIGHBOURS:
            here, there = _pair_slices(rows, cols, dr, dc)
            ok = free[here] & free[there]
            if dc:  # a diagonal: no corner cutting, both orthogonal neighbours free
                side_a, side_b = _pair_slices(rows, cols, dr, 0)[1], _pair_slices(rows, cols, 0, dc)[1]
                ok &= free[side_a[0], here[1]] & free[here[0], side_b[1]]
            ia, ib = index[here][ok], index[there][ok]
            src += [ia, ib]
            dst += [ib, ia]
            weight.append(np.full(2 * len(ia), cell * math.hypot(dr, dc)))
        n = rows * cols
        return csr_matrix((np.concatenate(weight), (np.concatenate(src), np.concatenate(dst))), shape=(n, n))

    @cached_property
    def _labels(self) -> NDArray[np.int32]:
        """Connected component of every cell (flat index): a search from a cell reaches
        exactly the cells that share its label (a blocked cell is alone in its own)."""
        _, labels = connected_components(self._graph, directed=False)
        return np.asarray(labels, dtype=np.int32)

    @cached_property
    def _centres(self) -> tuple[list[float], list[float]]:
        """Cell-centre x per column and y per row, as Python floats (``centre_rc``'s values)."""
        xs, ys = self.spec.centres()
        return xs.tolist(), ys.tolist()

    def _component_cells(self, label: int) -> NDArray[np.intp]:
        """The cells of one component, row-major (as ``np.argwhere`` of its mask), cached."""
        cells = self._components.get(label)
        if cells is None:
            cells = self._components[label] = np.argwhere(self._labels.reshape(self.free.shape) == label)
        return cells

    def is_free(self, x: float, y: float) -> bool:
        """Whether the cell containing the point is navigable (outside the grid: no)."""
        if not self.spec.contains(x, y):
            return False
        return bool(self.free[self.spec.index_rc(x, y)])

    def _nearest_cell(self, x: float, y: float, mask: NDArray[np.bool_]) -> tuple[int, int]:
        """The cell of ``mask`` whose centre is nearest to the point."""
        return self._nearest_of(x, y, np.argwhere(mask))

    def _nearest_of(self, x: float, y: float, cells: NDArray[np.intp]) -> tuple[int, int]:
        """The cell of ``cells`` (row-major) whose centre is nearest (the first on ties)."""
        if len(cells) == 0:
            raise ValueError("no free cell in the scene")
        xs, ys = self.spec.centres()
        dist = (xs[cells[:, 1]] - x) ** 2 + (ys[cells[:, 0]] - y) ** 2
        row, col = cells[int(np.argmin(dist))]
        return int(row), int(col)

    def _start_cell(self, x: float, y: float) -> tuple[int, int]:
        row, col = self.spec.index_rc(x, y)
        return (row, col) if self.is_free(x, y) else self._nearest_cell(x, y, self.free)

    def shortest_path(self, start: XY, goal: XY) -> tuple[list[XY], bool] | None:
        """Shortest free path from ``start`` towards ``goal``.

        Returns the waypoints (start first) and whether the goal itself was reachable;
        when it was not, the path ends at the reachable cell nearest to the goal. None
        when the start has no free cell at all.
        """
        planned = self._grid_path(start, goal)
        if planned is None:
            return None
        points, exact = planned
        return list(self._pulled(points)), exact

    def _grid_path(self, start: XY, goal: XY) -> tuple[list[XY], bool] | None:
        """The path's points before shortening: the start, the grid path's cell centres,
        the end (the goal, or the reachable cell nearest to it); and whether it is the goal."""
        if not self.free.any():
            return None
        cols = self.spec.cols
        srow, scol = self._start_cell(*start)
        source = srow * cols + scol
        label = int(self._labels[source])
        grow, gcol = self.spec.index_rc(*goal)
        exact = self.is_free(*goal) and int(self._labels[grow * cols + gcol]) == label
        if not exact:
            grow, gcol = self._nearest_of(*goal, self._component_cells(label))
        target = grow * cols + gcol
        pred = self._predecessors(source, target, math.dist((srow, scol), (grow, gcol)) * self.spec.cell)
        chain = [target]
        while chain[-1] != source:
            chain.append(int(pred[chain[-1]]))
        xs, ys = self._centres
        cells = [(xs[i % cols], ys[i // cols]) for i in reversed(chain)]
        end = (float(goal[0]), float(goal[1])) if exact else cells[-1]
        # A start off the free cells (e.g. nudged into the inflation) first steps onto
        # the nearest free cell's centre; otherwise the start lies in the first cell.
        mids = cells[1:-1] if self.is_free(*start) else cells[:-1]
        return [(float(start[0]), float(start[1])), *mids, end], exact

    def _predecessors(self, source: int, target: int, straight_m: float) -> NDArray[np.int32]:
        """Dijkstra's predecessors from ``source``, searched only as far as ``target``
        (same component): the limit starts at 1.5 x the straight line plus 0.5 m and
        doubles until the target is settled (the whole grid past any path's length)."""
        limit, longest = 1.5 * straight_m + 0.5, math.sqrt(2.0) * self.spec.cell * self.free.size
        while True:
            dist, pred = dijkstra(self._graph, indices=source, return_predecessors=True, limit=limit)
            if math.isfinite(dist[target]):
                return np.asarray(pred)
            if math.isinf(limit):
                raise RuntimeError("the target is not connected to the start")  # labels say it is
            limit = 2.0 * limit if limit < longest else math.inf

    def segment_free(self, a: XY, b: XY) -> bool:
        """Whether every cell the straight segment passes through is free."""
        spec = self.spec
        steps = max(1, math.ceil(math.dist(a, b) / (spec.cell / 4.0)))
        ts = _unit_steps(steps + 1)
        # The samples' cells as GridSpec.cells_rc computes them, one axis at a time.
        ix = np.floor(((a[0] + ts * (b[0] - a[0])) - spec.x0) / spec.cell).astype(np.int64)
        iy = np.floor(((a[1] + ts * (b[1] - a[1])) - spec.y0) / spec.cell).astype(np.int64)
        if not ((ix >= 0) & (ix < spec.nx) & (iy >= 0) & (iy < spec.ny)).all():
            return False
        return bool(self.free[iy, ix].all())

    def _pulled(self, points: list[XY]) -> Iterator[XY]:
        """Greedy string pulling: from each kept waypoint, skip ahead while in sight.

        Scanning forward (not back from the goal) keeps this linear in the path length,
        and yields each waypoint as soon as it is known: a move stops asking once it has
        walked its step. Sight lines are checked a batch at a time (4, 8, ... 32 of the
        next points), the same checks as one :meth:`segment_free` each.
        """
        yield points[0]
        i, n = 0, len(points)
        while i < n - 1:
            j, batch = i + 1, 4
            while j + 1 < n:
                ends = points[j + 1 : j + 1 + batch]
                in_sight = self._in_sight(points[i], ends)
                j += in_sight
                if in_sight < len(ends):
                    break
                batch = min(2 * batch, 32)
            yield points[j]
            i = j

    def _in_sight(self, a: XY, ends: list[XY]) -> int:
        """How many of ``ends``, from the first, ``segment_free(a, end)`` holds for."""
        spec = self.spec
        counts = [max(1, math.ceil(math.dist(a, b) / (spec.cell / 4.0))) + 1 for b in ends]
        ts = np.concatenate([_unit_steps(c) for c in counts])
        dx = np.repeat(np.array([b[0] - a[0] for b in ends]), counts)
        dy = np.repeat(np.array([b[1] - a[1] for b in ends]), counts)
        ix = np.floor(((a[0] + ts * dx) - spec.x0) / spec.cell).astype(np.int64)
        iy = np.floor(((a[1] + ts * dy) - spec.y0) / spec.cell).astype(np.int64)
        inside = (ix >= 0) & (ix < spec.nx) & (iy >= 0) & (iy < spec.ny)
        ok = inside & self.free[np.where(inside, iy, 0), np.where(inside, ix, 0)]
        starts = np.cumsum([0, *counts[:-1]])
        blocked = np.flatnonzero(~np.logical_and.reduceat(ok, starts))
        return int(blocked[0]) if len(blocked) else len(ends)

    def move(self, start: Pose2D, goal_xy: XY, goal_yaw: float, max_step_m: float) -> MoveResult:
        """Follow the shortest free path towards the goal for at most ``max_step_m``."""
        planned = self._grid_path(start.position(), goal_xy)
        if planned is None:
            return MoveResult(start, (start.position(),), 0.0, False, True, start.position())
        points, exact = planned
        walked, length = _truncate(self._pulled(points), max_step_m)
        end = points[-1]  # the shortened path's last point too
        reached = walked[-1] == end
        if reached:
            yaw = goal_yaw
        elif len(walked) >= 2 and walked[-1] != walked[-2]:
            (ax, ay), (bx, by) = walked[-2], walked[-1]
            yaw = math.atan2(by - ay, bx - ax)
        else:
            yaw = start.yaw
        pose = Pose2D(walked[-1][0], walked[-1][1], wrap_angle(yaw))
        return MoveResult(pose, tuple(walked), length, reached, not exact, end)

    def sample_free_poses(self, rng: np.random.Generator, count: int, min_separation_m: float = 1.0) -> list[Pose2D]:
        """``count`` poses on free cells of the largest connected free region.

        Poses are at least ``min_separation_m`` apart where the region allows it (the
        separation is halved after repeated failures rather than giving up).
        """
        labels, n = ndimage.label(self.free, structure=np.ones((3, 3), dtype=bool))
        if n == 0:
            raise ValueError("no free cell in the scene")
        largest = 1 + int(np.argmax(np.bincount(labels.ravel())[1:]))
        cells = np.argwhere(labels == largest)
        poses: list[Pose2D] = []
        separation, failures = min_separation_m, 0
        while len(poses) < count:
            row, col = cells[int(rng.integers(len(cells)))]
            x, y = self.spec.centre_rc(int(row), int(col))
            if all(math.hypot(x - p.x, y - p.y) >= separation for p in poses):
                poses.append(Pose2D(x, y, float(rng.uniform(-math.pi, math.pi))))
                continue
            failures += 1
            if failures % 200 == 0:
                separation /= 2.0
        return poses

    def distance_matrix(self, start: XY, points: list[XY]) -> NDArray[np.float64]:
        """Shortest-path metres between ``start`` (index 0) and ``points`` (1..n), each
        taken at its nearest cell reachable from the start (inf where none is)."""
        reachable = self.reachable_from(*start)
        srow, scol = self.spec.index_rc(*start) if self.is_free(*start) else self._nearest_cell(*start, reachable)
        cols = self.spec.cols
        cells = [srow * cols + scol]
        for x, y in points:
            row, col = self._nearest_cell(x, y, reachable)
            cells.append(row * cols + col)
        dist = dijkstra(self._graph, indices=cells)
        return np.asarray(dist[:, cells], dtype=np.float64)

    def reachable_from(self, x: float, y: float) -> NDArray[np.bool_]:
        """Free cells connected to the point's cell (8-connected, as paths move)."""
        srow, scol = self._start_cell(x, y)
        label = self._labels[srow * self.spec.cols + scol]
        return np.asarray((self._labels == label).reshape(self.free.shape))


Slices = tuple[slice, slice]


def _pair_slices(rows: int, cols: int, dr: int, dc: int) -> tuple[Slices, Slices]:
    """Slices selecting every cell (r, c) and its neighbour (r + dr, c + dc), dr >= 0."""
    c0, c1 = max(0, -dc), cols - max(0, dc)
    return (slice(0, rows - dr), slice(c0, c1)), (slice(dr, rows), slice(c0 + dc, c1 + dc))


def path_length(path: list[XY] | tuple[XY, ...]) -> float:
    return float(sum(math.dist(a, b) for a, b in itertools.pairwise(path)))


def _truncate(path: Iterable[XY], max_len: float) -> tuple[list[XY], float]:
    """The path's prefix of at most ``max_len`` metres (cut inside a segment if need be);
    reads ``path`` only as far as the cut."""
    points = iter(path)
    out, total = [next(points)], 0.0
    for b in points:
        a = out[-1]
        seg = math.dist(a, b)
        if total + seg <= max_len + 1e-9:
            out.append(b)
            total += seg
            continue
        t = (max_len - total) / seg
        out.append((a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])))
        return out, max_len
    return out, total
