"""Axis-aligned box-room scenes rendered to depth with open3d's ``RaycastingScene``.

Real geometry for the mapping tests and benchmarks (not a stand-in for the simulator):
rooms on a regular layout, walls with door gaps, a floor slab, optional furniture boxes.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import open3d as o3d
import open3d.core as o3c
from numpy.typing import NDArray

from commcp_runtime.grid import FloatArray

WALL_HEIGHT_M = 2.5
WALL_THICKNESS_M = 0.1
DOOR_WIDTH_M = 1.0


@dataclass(frozen=True)
class Box:
    xmin: float
    ymin: float
    zmin: float
    xmax: float
    ymax: float
    zmax: float

    def mesh(self) -> o3d.t.geometry.TriangleMesh:
        size = (self.xmax - self.xmin, self.ymax - self.ymin, self.zmax - self.zmin)
        legacy = o3d.geometry.TriangleMesh.create_box(*size)
        legacy.translate((self.xmin, self.ymin, self.zmin))
        return o3d.t.geometry.TriangleMesh.from_legacy(legacy)


class BoxScene:
    """A set of boxes that can be rendered to z-depth from any camera."""

    def __init__(self, boxes: list[Box], bounds: tuple[float, float, float, float]) -> None:
        self.boxes = boxes
        self.bounds = bounds
        self._scene = o3d.t.geometry.RaycastingScene()
        for box in boxes:
            self._scene.add_triangles(box.mesh())

    def render_depth(
        self, k: FloatArray, c2w: FloatArray, width: int, height: int, depth_max_m: float = 10.0
    ) -> NDArray[np.float32]:
        """z-depth (metres, 0 where nothing is hit within ``depth_max_m``)."""
        rays = self._scene.create_rays_pinhole(
            o3c.Tensor.from_numpy(np.ascontiguousarray(k, dtype=np.float64)),
            o3c.Tensor.from_numpy(np.ascontiguousarray(np.linalg.inv(c2w))),
            width,
            height,
        )
        # Ray directions have camera-frame z = 1, so t_hit is the z-depth (REFERENCE §8).
        t = self._scene.cast_rays(rays)["t_hit"].numpy().astype(np.float32)
        t[~np.isfinite(t) | (t > depth_max_m)] = 0.0
        return np.asarray(t, dtype=np.float32)


def _wall_x(x: float, y0: float, y1: float, doors: list[float]) -> list[Box]:
    """A wall along y at x, with a door gap centred at each y in ``doors``."""
    return _split(y0, y1, doors, lambda a, b: Box(x - 0.05, a, 0.0, x + 0.05, b, WALL_HEIGHT_M))


def _wall_y(y: float, x0: float, x1: float, doors: list[float]) -> list[Box]:
    return _split(x0, x1, doors, lambda a, b: Box(a, y - 0.05, 0.0, b, y + 0.05, WALL_HEIGHT_M))


def _split(lo: float, hi: float, doors: list[float], make: Callable[[float, float], Box]) -> list[Box]:
    edges = [lo]
    for d in sorted(doors):
        edges += [d - DOOR_WIDTH_M / 2, d + DOOR_WIDTH_M / 2]
    edges.append(hi)
    return [make(a, b) for a, b in zip(edges[::2], edges[1::2], strict=True) if b > a]


def room_grid_scene(rooms_x: int, rooms_y: int, room_m: float = 5.0, furniture: bool = True) -> BoxScene:
    """``rooms_x`` × ``rooms_y`` square rooms of side ``room_m`` from the origin, each
    inner wall with a door in its middle, and (optionally) a table-sized box per room."""
    w, h = rooms_x * room_m, rooms_y * room_m
    boxes = [Box(-0.5, -0.5, -0.1, w + 0.5, h + 0.5, 0.0)]  # floor slab, top at z = 0
    boxes += _wall_x(0.0, 0.0, h, []) + _wall_x(w, 0.0, h, [])
    boxes += _wall_y(0.0, 0.0, w, []) + _wall_y(h, 0.0, w, [])
    for i in range(1, rooms_x):
        centres = [(j + 0.5) * room_m for j in range(rooms_y)]
        boxes += _wall_x(i * room_m, 0.0, h, centres)
    for j in range(1, rooms_y):
        centres = [(i + 0.5) * room_m for i in range(rooms_x)]
        boxes += _wall_y(j * room_m, 0.0, w, centres)
    if furniture:
        for i in range(rooms_x):
            for j in range(rooms_y):
                x, y = i * room_m + 0.7, j * room_m + 0.7
                boxes.append(Box(x, y, 0.0, x + 1.2, y + 0.6, 0.75))
    return BoxScene(boxes, (0.0, 0.0, w, h))


def two_room_scene() -> BoxScene:
    """Two 5 m × 4 m rooms side by side (x in [0, 10]), a 1 m door at (5, 2)."""
    boxes = [Box(-0.5, -0.5, -0.1, 10.5, 4.5, 0.0)]
    boxes += _wall_x(0.0, 0.0, 4.0, []) + _wall_x(10.0, 0.0, 4.0, [])
    boxes += _wall_x(5.0, 0.0, 4.0, [2.0])
    boxes += _wall_y(0.0, 0.0, 10.0, []) + _wall_y(4.0, 0.0, 10.0, [])
    return BoxScene(boxes, (0.0, 0.0, 10.0, 4.0))
