"""Occupancy rasterization shared by the generator (reachability checks) and navigation.

Grids here are in image order on a :class:`~commcp_runtime.grid.GridSpec`: cell
``(row, col)`` has its centre at ``(x0 + (col + 0.5) * cell, y0 + (row + 0.5) * cell)``;
rows grow with y. A cell is an obstacle when its centre lies inside (or on the edge of) a
wall or footprint box; inflation then blocks every cell whose centre is within the robot
radius of one.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from commcp_runtime.grid import GridSpec
from sim_host.world.model import WALL_THICKNESS, Rect, SceneObject, Wall

BoolGrid = NDArray[np.bool_]
# An oriented box on the floor: centre x, centre y, half width, half depth, yaw.
Box2D = tuple[float, float, float, float, float]

# Objects flatter than this (mats, napkins on the floor) do not stop a robot.
MIN_OBSTACLE_HEIGHT = 0.05
_EPS = 1e-6


def wall_boxes(walls: Iterable[Wall]) -> list[Box2D]:
    """Solid wall pieces as boxes.

    A wall's two outer ends are lengthened by half a thickness so that corners close;
    the edges of door gaps are not, so a doorway keeps its full width.
    """
    half_t = WALL_THICKNESS / 2.0
    boxes: list[Box2D] = []
    for wall in walls:
        axis = 0 if wall.along_x else 1
        for a, b in wall.solid_pieces():
            lo = a[axis] - (half_t if a == wall.start else 0.0)
            hi = b[axis] + (half_t if b == wall.end else 0.0)
            mid = (lo + hi) / 2.0
            cx, cy = (mid, a[1]) if wall.along_x else (a[0], mid)
            yaw = 0.0 if wall.along_x else math.pi / 2.0
            boxes.append((cx, cy, (hi - lo) / 2.0, half_t, yaw))
    return boxes


def object_box(obj: SceneObject) -> Box2D:
    return (obj.position[0], obj.position[1], obj.size[0] / 2.0, obj.size[1] / 2.0, obj.yaw)


def obstacle_objects(objects: Iterable[SceneObject]) -> list[SceneObject]:
    """Objects that block a robot: those standing on the floor and tall enough."""
    return [o for o in objects if o.on_floor and o.size[2] >= MIN_OBSTACLE_HEIGHT]


def rasterize(spec: GridSpec, boxes: Iterable[Box2D], grid: BoolGrid | None = None) -> BoolGrid:
    """Mark every cell whose centre lies in one of the boxes."""
    out = spec.zeros_rc(np.bool_) if grid is None else grid
    xs, ys = spec.centres()
    for cx, cy, hw, hd, yaw in boxes:
        reach = math.hypot(hw, hd)
        c0, c1 = np.searchsorted(xs, [cx - reach - _EPS, cx + reach + _EPS])
        r0, r1 = np.searchsorted(ys, [cy - reach - _EPS, cy + reach + _EPS])
        if c0 >= c1 or r0 >= r1:
            continue
        dx = xs[c0:c1][None, :] - cx
        dy = ys[r0:r1][:, None] - cy
        c, s = math.cos(yaw), math.sin(yaw)
        u = np.abs(c * dx + s * dy)
        v = np.abs(-s * dx + c * dy)
        out[r0:r1, c0:c1] |= (u <= hw + _EPS) & (v <= hd + _EPS)
    return out


def inflate(obstacles: BoolGrid, radius: float, cell: float) -> BoolGrid:
    """Cells whose centre is within ``radius`` of an obstacle cell's centre."""
    if radius <= 0.0 or not obstacles.any():
        return obstacles.copy()
    dist = ndimage.distance_transform_edt(~obstacles) * cell
    return np.asarray(dist <= radius + _EPS)


def inside_rects(spec: GridSpec, rects: Iterable[Rect]) -> BoolGrid:
    """Cells whose centre lies in one of the (axis-aligned) rectangles."""
    boxes = [((x0 + x1) / 2, (y0 + y1) / 2, (x1 - x0) / 2, (y1 - y0) / 2, 0.0) for x0, y0, x1, y1 in rects]
    return rasterize(spec, boxes)


def free_space(
    spec: GridSpec,
    rects: Iterable[Rect],
    walls: Iterable[Wall],
    objects: Iterable[SceneObject],
    robot_radius: float,
) -> BoolGrid:
    """Navigable cells: inside the rooms, clear of inflated walls and obstacles."""
    obstacles = rasterize(spec, wall_boxes(walls))
    rasterize(spec, [object_box(o) for o in obstacle_objects(objects)], obstacles)
    return inside_rects(spec, rects) & ~inflate(obstacles, robot_radius, spec.cell)


def component_count(free: BoolGrid) -> int:
    """Number of 8-connected components of free cells."""
    _, count = ndimage.label(free, structure=np.ones((3, 3), dtype=bool))
    return int(count)
