"""CPU rendering of a scene with open3d's raycasting scene: RGB, z-depth and instance ids.

The whole scene (floor, walls with door lintels, every object as a box) is one triangle
mesh; per-triangle tables map a hit back to its instance id, colour and normal. The mesh
is built once per scene and rendered from many poses. Rays are generated here (not by
``create_rays_pinhole``) so pixel centres follow :func:`commcp_runtime.geometry.intrinsics`
exactly: pixel ``(u, v)`` looks along ``((u - cx) / f, (v - cy) / f, 1)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import open3d as o3d
from numpy.typing import NDArray

from commcp_runtime import household as hh
from commcp_runtime.geometry import Pose2D, camera_to_world, intrinsics
from sim_host.world.grid import wall_boxes
from sim_host.world.model import DOOR_HEIGHT, Scene

SURFACE_NONE, SURFACE_FLOOR, SURFACE_WALL, SURFACE_OBJECT = 0, 1, 2, 3
_AMBIENT = 0.35
_LIGHT = np.array([0.3, 0.5, 1.0]) / np.linalg.norm([0.3, 0.5, 1.0])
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
class Camera:
    """Image size, field of view and mounting of a robot's camera."""

    width: int
    height: int
    hfov_deg: float
    height_m: float = 1.5
    tilt_deg: float = -30.0
    max_depth_m: float = 10.0


@dataclass(frozen=True)
class Frame:
    """One rendered view. ``depth`` is z-depth in metres (0: no hit within range)."""

    rgb: NDArray[np.uint8]  # H x W x 3
    depth: NDArray[np.float32]  # H x W
    instance_ids: NDArray[np.int32]  # H x W, 0 for floor, walls and misses
    surface: NDArray[np.int8]  # H x W, SURFACE_* per pixel
    k: NDArray[np.float64]  # 3 x 3 intrinsics
    c2w: NDArray[np.float64]  # 4 x 4 camera-to-world


@dataclass
class _MeshParts:
    vertices: list[NDArray[np.float64]]
    triangles: list[NDArray[np.int64]]
    instance: list[int]
    rgb: list[tuple[int, int, int]]
    surface: list[int]
    count: int = 0

    def add_box(
        self,
        centre: NDArray[np.float64],
        size: NDArray[np.float64],
        yaw: float,
        instance: int,
        rgb: tuple[int, int, int],
        surface: int,
    ) -> None:
        c, s = math.cos(yaw), math.sin(yaw)
        rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        self.vertices.append((_CORNERS * size) @ rot.T + centre)
        self.triangles.append(_BOX_TRIS + self.count)
        self.count += 8
        self.instance.append(instance)
        self.rgb.append(rgb)
        self.surface.append(surface)


def _scene_parts(scene: Scene) -> _MeshParts:
    parts = _MeshParts([], [], [], [], [])
    x0, y0, x1, y1 = scene.bounds
    # The floor is a thin slab whose top face is z = 0.
    parts.add_box(
        np.array([(x0 + x1) / 2, (y0 + y1) / 2, -0.025]),
        np.array([x1 - x0, y1 - y0, 0.05]),
        0.0,
        0,
        hh.FLOOR_RGB,
        SURFACE_FLOOR,
    )
    height = scene.wall_height
    for cx, cy, hl, ht, yaw in wall_boxes(scene.walls):
        parts.add_box(
            np.array([cx, cy, height / 2]), np.array([2 * hl, 2 * ht, height]), yaw, 0, hh.WALL_RGB, SURFACE_WALL
        )
    for door in scene.doors:  # the lintel above each doorway
        length = (door.width, 0.1) if door.along_x else (0.1, door.width)
        parts.add_box(
            np.array([*door.center, (DOOR_HEIGHT + height) / 2]),
            np.array([*length, height - DOOR_HEIGHT]),
            0.0,
            0,
            hh.WALL_RGB,
            SURFACE_WALL,
        )
    for obj in scene.objects:
        parts.add_box(np.array(obj.position), np.array(obj.size), obj.yaw, obj.instance_id, obj.rgb, SURFACE_OBJECT)
    return parts


@lru_cache(maxsize=8)
def _camera_rays(width: int, height: int, hfov_deg: float) -> NDArray[np.float32]:
    """Camera-frame ray directions with z = 1, 3 x (pixels, row-major).

    Kept as 3 x N so that rotating them is one BLAS matrix product (N x 3 @ 3 x 3 in
    numpy is several times slower).
    """
    k = intrinsics(width, height, hfov_deg)
    cols, rows = np.meshgrid(np.arange(width), np.arange(height))
    dirs = np.stack(
        [(cols - k[0, 2]) / k[0, 0], (rows - k[1, 2]) / k[1, 1], np.ones_like(cols, dtype=np.float64)], axis=-1
    )
    flat = np.ascontiguousarray(dirs.reshape(-1, 3).T, dtype=np.float32)
    flat.setflags(write=False)
    return flat


class SceneRenderer:
    """Renders one scene from any camera pose; build once, render many times."""

    def __init__(self, scene: Scene) -> None:
        parts = _scene_parts(scene)
        vertices = np.concatenate(parts.vertices).astype(np.float32)
        triangles = np.concatenate(parts.triangles).astype(np.uint32)
        self._raycaster = o3d.t.geometry.RaycastingScene()
        self._raycaster.add_triangles(o3d.core.Tensor.from_numpy(vertices), o3d.core.Tensor.from_numpy(triangles))
        per_tri = len(_BOX_TRIS)
        # Tables indexed by triangle id; the rows after the last triangle stand for "no hit".
        self._tri_instance = np.repeat(np.array([*parts.instance, 0], np.int32), per_tri)
        self._tri_surface = np.repeat(np.array([*parts.surface, 0], np.int8), per_tri)
        rgb = np.repeat(np.array(parts.rgb, np.float32), per_tri, axis=0)
        tri_v = vertices[triangles].astype(np.float64)
        normals = np.cross(tri_v[:, 1] - tri_v[:, 0], tri_v[:, 2] - tri_v[:, 0])
        normals /= np.linalg.norm(normals, axis=1, keepdims=True)
        # Two-sided Lambert with ambient: walls seen from either side are lit alike.
        shade = _AMBIENT + (1.0 - _AMBIENT) * np.abs(normals @ _LIGHT)
        lit = np.vstack([rgb * shade[:, None], np.zeros((per_tri, 3))])
        self._tri_rgb = np.clip(np.round(lit), 0, 255).astype(np.uint8)
        self._miss_row = len(triangles)
        self.triangle_count = len(triangles)
        self._plane_n, self._plane_c = triangle_planes(vertices, triangles)

    def render(self, pose: Pose2D, camera: Camera) -> Frame:
        """RGB, depth, instance ids and surface kinds seen from ``pose``."""
        k = intrinsics(camera.width, camera.height, camera.hfov_deg)
        c2w = camera_to_world(pose, camera.height_m, camera.tilt_deg)
        cam_dirs = _camera_rays(camera.width, camera.height, camera.hfov_deg)
        # World ray directions (z-depth = ray parameter) by element-wise float64 operations
        # only: no BLAS product, whose rounding depends on the CPU's kernel.
        origin, rot = c2w[:3, 3], c2w[:3, :3]
        dirs = np.stack([rot[i, 0] * cam_dirs[0] + rot[i, 1] * cam_dirs[1] + rot[i, 2] for i in range(3)])
        rays = np.empty((cam_dirs.shape[1], 6), dtype=np.float32)
        rays[:, :3] = origin
        rays[:, 3:] = dirs.T
        # One thread per cast: the sim serves its robots from a thread pool and episodes run side by side.
        hits = self._raycaster.cast_rays(o3d.core.Tensor.from_numpy(rays), nthreads=1)
        tri = hits["primitive_ids"].numpy().astype(np.int64)
        tri[~np.isfinite(hits["t_hit"].numpy())] = self._miss_row
        # The ray caster only says which triangle a ray hits; its t_hit differs in the last
        # bits between CPU instruction sets (Embree's SIMD kernels), and the agents' maps
        # bin depth points into cells, so one bit can move a cell and change an episode.
        # The depth is recomputed from the hit triangle's plane with IEEE-exact
        # element-wise float64 operations, the same on every machine.
        n = self._plane_n[:, tri]
        with np.errstate(divide="ignore", invalid="ignore"):
            depth64 = (self._plane_c[tri] - _dot3(n, origin[:, None])) / _dot3(n, dirs)
        miss = ~((depth64 > 0.0) & (depth64 <= camera.max_depth_m))  # NaN and inf compare False
        depth = depth64.astype(np.float32)
        depth[miss] = 0.0
        tri[miss] = self._miss_row
        shape = (camera.height, camera.width)
        return Frame(
            rgb=np.take(self._tri_rgb, tri, axis=0).reshape(*shape, 3),
            depth=depth.reshape(shape),
            instance_ids=np.take(self._tri_instance, tri).reshape(shape),
            surface=np.take(self._tri_surface, tri).reshape(shape),
            k=k,
            c2w=c2w,
        )


def triangle_planes(
    vertices: NDArray[np.float32], triangles: NDArray[np.integer]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Each triangle's plane n . x = c in float64, as (n: 3 x (T + 1), c: T + 1); the last
    column / entry (n = 0, c = inf) stands for "no hit". ``render`` takes its depth from
    these, not from the ray caster's arithmetic."""
    tri_v = vertices[triangles].astype(np.float64)
    n = np.cross(tri_v[:, 1] - tri_v[:, 0], tri_v[:, 2] - tri_v[:, 0])
    c = _dot3(n.T, tri_v[:, 0].T)
    return np.vstack([n, np.zeros((1, 3))]).T.copy(), np.append(c, np.inf)


def _dot3(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    """Row-wise a . b over the first axis of 3 x N arrays, by separate multiplies and adds
    (no fused or blocked BLAS arithmetic, so the result is bit-identical everywhere)."""
    return np.asarray((a[0] * b[0] + a[1] * b[1]) + a[2] * b[2])


def pixel_counts(instance_ids: NDArray[np.int32]) -> dict[int, int]:
    """Pixels per object instance in an id image (background 0 left out)."""
    flat = instance_ids.reshape(-1)
    if flat.size == 0:
        return {}
    if int(flat.min()) < 0:  # ids are non-negative; keep the general path for anything else
        ids, counts = np.unique(flat, return_counts=True)
        return {int(i): int(c) for i, c in zip(ids, counts, strict=True) if i != 0}
    per_id = np.bincount(flat)  # a counting pass: several times cheaper than np.unique's sort
    return {int(i): int(per_id[i]) for i in np.flatnonzero(per_id) if i != 0}


def visible_objects(instance_ids: NDArray[np.int32], min_pixels: int = 1) -> list[int]:
    """Instance ids covering at least ``min_pixels`` pixels, ascending."""
    return sorted(i for i, c in pixel_counts(instance_ids).items() if c >= min_pixels)
