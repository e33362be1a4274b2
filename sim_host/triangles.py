"""The triangle soup a world renders and navigates: vertices, triangles and per-triangle
instance id, surface kind and colour, z up.

Every world source builds one :class:`Triangles`: the box scenes (procedural and scene
files) with :func:`box_triangles`, mesh scenes from the mesh's own faces
(:mod:`sim_host.mesh`). The renderer (:class:`sim_host.render.TriangleRenderer`) and, for
meshes, the navigation grid (:mod:`sim_host.mesh_space`) read nothing else.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from commcp_runtime import household as hh
from sim_host.world.model import DOOR_HEIGHT, Scene
from sim_host.world.occupancy import wall_boxes

SURFACE_NONE, SURFACE_FLOOR, SURFACE_WALL, SURFACE_OBJECT = 0, 1, 2, 3

# Colours of a box scene's building itself (not objects): its walls and floor.
WALL_RGB: hh.RGB = (210, 205, 195)
FLOOR_RGB: hh.RGB = (160, 140, 115)

# Box corners (unit cube, centred) and its 12 triangles, wound counter-clockwise outside.
_CORNERS = np.array([[x, y, z] for z in (-0.5, 0.5) for y in (-0.5, 0.5) for x in (-0.5, 0.5)])
_BOX_TRIS = np.array(
    [
        [0, 2, 1],
        [1, 2, 3],
        [4, 5, 6],
        [5, 7, 6],  # bottom, top
        [0, 1, 4],
        [1, 5, 4],
        [2, 6, 3],
        [3, 6, 7],  # -y, +y
        [0, 4, 2],
        [2, 4, 6],
        [1, 3, 5],
        [3, 7, 5],  # -x, +x
    ]
)


@dataclass(frozen=True)
class Triangles:
    """A triangle mesh with one instance id (0: none), surface kind and colour per face."""

    vertices: NDArray[np.float32]  # V x 3, z up
    triangles: NDArray[np.uint32]  # T x 3
    instance: NDArray[np.int32]  # T
    surface: NDArray[np.int8]  # T, SURFACE_*
    rgb: NDArray[np.uint8]  # T x 3, the faces' own (unlit) colours

    def __post_init__(self) -> None:
        t = len(self.triangles)
        if self.vertices.ndim != 2 or self.vertices.shape[1] != 3 or self.vertices.dtype != np.float32:
            raise ValueError(f"vertices must be float32 V x 3, got {self.vertices.dtype} {self.vertices.shape}")
        if self.triangles.ndim != 2 or self.triangles.shape[1] != 3 or self.triangles.dtype != np.uint32:
            raise ValueError(f"triangles must be uint32 T x 3, got {self.triangles.dtype} {self.triangles.shape}")
        if t and int(self.triangles.max()) >= len(self.vertices):
            raise ValueError("a triangle names a vertex that does not exist")
        for name, arr, shape, dtype in (
            ("instance", self.instance, (t,), np.int32),
            ("surface", self.surface, (t,), np.int8),
            ("rgb", self.rgb, (t, 3), np.uint8),
        ):
            if arr.shape != shape or arr.dtype != dtype:
                raise ValueError(f"{name} must be {np.dtype(dtype)} {shape}, got {arr.dtype} {arr.shape}")

    @property
    def count(self) -> int:
        return len(self.triangles)

    def unit_normals(self) -> NDArray[np.float64]:
        """Each face's unit normal (from its winding; zero for a degenerate face)."""
        tri_v = self.vertices[self.triangles].astype(np.float64)
        normals = np.cross(tri_v[:, 1] - tri_v[:, 0], tri_v[:, 2] - tri_v[:, 0])
        length = np.linalg.norm(normals, axis=1, keepdims=True)
        return np.asarray(normals / np.where(length > 0, length, 1.0))

    def areas(self) -> NDArray[np.float64]:
        tri_v = self.vertices[self.triangles].astype(np.float64)
        return np.asarray(np.linalg.norm(np.cross(tri_v[:, 1] - tri_v[:, 0], tri_v[:, 2] - tri_v[:, 0]), axis=1) / 2)


@dataclass
class _BoxParts:
    vertices: list[NDArray[np.float64]] = field(default_factory=list)
    instance: list[int] = field(default_factory=list)
    rgb: list[tuple[int, int, int]] = field(default_factory=list)
    surface: list[int] = field(default_factory=list)

    def add(
        self,
        centre: NDArray[np.float64],
        size: NDArray[np.float64],
        yaw: float,
        instance: int,
        rgb: hh.RGB,
        surface: int,
    ) -> None:
        c, s = math.cos(yaw), math.sin(yaw)
        rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        self.vertices.append((_CORNERS * size) @ rot.T + centre)
        self.instance.append(instance)
        self.rgb.append(rgb)
        self.surface.append(surface)

    def triangles(self) -> Triangles:
        per_box = len(_BOX_TRIS)
        count = len(self.vertices)
        tris = np.concatenate([_BOX_TRIS + 8 * i for i in range(count)]) if count else np.zeros((0, 3), int)
        return Triangles(
            vertices=np.concatenate(self.vertices).astype(np.float32),
            triangles=tris.astype(np.uint32),
            instance=np.repeat(np.array(self.instance, np.int32), per_box),
            surface=np.repeat(np.array(self.surface, np.int8), per_box),
            rgb=np.repeat(np.array(self.rgb, np.uint8).reshape(-1, 3), per_box, axis=0),
        )


def box_triangles(scene: Scene) -> Triangles:
    """A box scene as triangles: the floor slab (top face z = 0), the walls, a lintel above
    each doorway, and every object as its oriented box."""
    parts = _BoxParts()
    x0, y0, x1, y1 = scene.bounds
    floor_centre = np.array([(x0 + x1) / 2, (y0 + y1) / 2, -0.025])
    parts.add(floor_centre, np.array([x1 - x0, y1 - y0, 0.05]), 0.0, 0, FLOOR_RGB, SURFACE_FLOOR)
    height = scene.wall_height
    for cx, cy, hl, ht, yaw in wall_boxes(scene.walls):
        size = np.array([2 * hl, 2 * ht, height])
        parts.add(np.array([cx, cy, height / 2]), size, yaw, 0, WALL_RGB, SURFACE_WALL)
    for door in scene.doors:  # the lintel above each doorway
        length = (door.width, 0.1) if door.along_x else (0.1, door.width)
        centre = np.array([*door.center, (DOOR_HEIGHT + height) / 2])
        parts.add(centre, np.array([*length, height - DOOR_HEIGHT]), 0.0, 0, WALL_RGB, SURFACE_WALL)
    for obj in scene.objects:
        parts.add(np.array(obj.position), np.array(obj.size), obj.yaw, obj.instance_id, obj.rgb, SURFACE_OBJECT)
    return parts.triangles()
