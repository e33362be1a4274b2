"""The navigation grid's planner as it was before moves were bounded by the move: a
Dijkstra over the whole grid from the start for every path, the reachable cells from its
finite distances, and the whole path shortened before truncation. Kept only here, as the
reference the bounded planner must equal bit for bit."""

from __future__ import annotations

import itertools
import math

import numpy as np
from numpy.typing import NDArray
from scipy.sparse.csgraph import dijkstra

from commcp_runtime.geometry import Pose2D, wrap_angle
from sim_host.navigation import MoveResult, NavGrid, _unit_steps

XY = tuple[float, float]


def segment_free(nav: NavGrid, a: XY, b: XY) -> bool:
    steps = max(1, math.ceil(math.dist(a, b) / (nav.spec.cell / 4.0)))
    ts = _unit_steps(steps + 1)
    samples = np.stack([a[0] + ts * (b[0] - a[0]), a[1] + ts * (b[1] - a[1])], axis=1)
    cells = nav.spec.cells_rc(samples)
    if not nav.spec.in_bounds_rc(cells).all():
        return False
    return bool(nav.free[cells[:, 0], cells[:, 1]].all())


def _nearest_cell(nav: NavGrid, x: float, y: float, mask: NDArray[np.bool_]) -> tuple[int, int]:
    cells = np.argwhere(mask)
    if len(cells) == 0:
        raise ValueError("no free cell in the scene")
    xs, ys = nav.spec.centres()
    dist = (xs[cells[:, 1]] - x) ** 2 + (ys[cells[:, 0]] - y) ** 2
    row, col = cells[int(np.argmin(dist))]
    return int(row), int(col)


def _start_cell(nav: NavGrid, x: float, y: float) -> tuple[int, int]:
    row, col = nav.spec.index_rc(x, y)
    return (row, col) if nav.is_free(x, y) else _nearest_cell(nav, x, y, nav.free)


def _shorten(nav: NavGrid, points: list[XY]) -> list[XY]:
    if len(points) <= 2:
        return points
    out, i = [points[0]], 0
    while i < len(points) - 1:
        j = i + 1
        while j + 1 < len(points) and segment_free(nav, points[i], points[j + 1]):
            j += 1
        out.append(points[j])
        i = j
    return out


def shortest_path(nav: NavGrid, start: XY, goal: XY) -> tuple[list[XY], bool] | None:
    found = grid_path(nav, start, goal)
    return None if found is None else (_shorten(nav, found[0]), found[1])


def grid_path(nav: NavGrid, start: XY, goal: XY) -> tuple[list[XY], bool] | None:
    """The path's points before shortening (the grid cells' centres between the ends)."""
    if not nav.free.any():
        return None
    srow, scol = _start_cell(nav, *start)
    cols = nav.spec.cols
    dist, pred = dijkstra(nav._graph, indices=srow * cols + scol, return_predecessors=True)
    reachable = np.isfinite(dist).reshape(nav.free.shape)
    grow, gcol = nav.spec.index_rc(*goal)
    exact = nav.is_free(*goal) and bool(reachable[grow, gcol])
    if not exact:
        grow, gcol = _nearest_cell(nav, *goal, reachable)
    chain = [grow * cols + gcol]
    while chain[-1] != srow * cols + scol:
        chain.append(int(pred[chain[-1]]))
    cells = [nav.spec.centre_rc(i // cols, i % cols) for i in reversed(chain)]
    end = (float(goal[0]), float(goal[1])) if exact else cells[-1]
    mids = cells[1:-1] if nav.is_free(*start) else cells[:-1]
    return [(float(start[0]), float(start[1])), *mids, end], exact


def _truncate(path: list[XY], max_len: float) -> tuple[list[XY], float]:
    out, total = [path[0]], 0.0
    for a, b in itertools.pairwise(path):
        seg = math.dist(a, b)
        if total + seg <= max_len + 1e-9:
            out.append(b)
            total += seg
            continue
        t = (max_len - total) / seg
        out.append((a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])))
        return out, max_len
    return out, total


def move(nav: NavGrid, start: Pose2D, goal_xy: XY, goal_yaw: float, max_step_m: float) -> MoveResult:
    found = shortest_path(nav, start.position(), goal_xy)
    if found is None:
        return MoveResult(start, (start.position(),), 0.0, False, True, start.position())
    path, exact = found
    walked, length = _truncate(path, max_step_m)
    reached = walked[-1] == path[-1]
    if reached:
        yaw = goal_yaw
    elif len(walked) >= 2 and walked[-1] != walked[-2]:
        (ax, ay), (bx, by) = walked[-2], walked[-1]
        yaw = math.atan2(by - ay, bx - ax)
    else:
        yaw = start.yaw
    pose = Pose2D(walked[-1][0], walked[-1][1], wrap_angle(yaw))
    return MoveResult(pose, tuple(walked), length, reached, not exact, path[-1])


def reachable_from(nav: NavGrid, x: float, y: float) -> NDArray[np.bool_]:
    srow, scol = _start_cell(nav, x, y)
    dist = dijkstra(nav._graph, indices=srow * nav.spec.cols + scol)
    return np.asarray(np.isfinite(dist).reshape(nav.free.shape))
