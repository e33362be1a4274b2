"""CPU rendering of a world's triangles with open3d's raycasting scene: RGB, z-depth and
instance ids.

The world is one triangle mesh (:class:`~sim_host.triangles.Triangles`: a box scene's
floor, walls, lintels and object boxes, or a mesh scene's own faces); per-triangle tables
map a hit back to its instance id, colour and normal. The renderer is built once per
world and renders from many poses. Rays are generated here (not by
``create_rays_pinhole``) so pixel centres follow :func:`commcp_runtime.geometry.intrinsics`
exactly: pixel ``(u, v)`` looks along ``((u - cx) / f, (v - cy) / f, 1)``.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from functools import lru_cache
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from commcp_runtime.config.sections import Renderer
from commcp_runtime.geometry import Pose2D, camera_to_world, intrinsics, world_to_camera
from sim_host.raster import RasterPicker
from sim_host.triangles import SURFACE_FLOOR as SURFACE_FLOOR
from sim_host.triangles import SURFACE_NONE as SURFACE_NONE
from sim_host.triangles import SURFACE_OBJECT as SURFACE_OBJECT
from sim_host.triangles import SURFACE_WALL as SURFACE_WALL
from sim_host.triangles import Triangles, box_triangles
from sim_host.world.model import Scene

if TYPE_CHECKING:
    import open3d as o3d

log = logging.getLogger(__name__)

# What finds the triangle of each pixel (docs/architecture.md, Rendering): the config's sim.renderer.
Picker = Renderer
PICKERS: tuple[Picker, ...] = ("raycast", "raster")
SOFTWARE_RASTER_TRIANGLES = 200_000  # above this a software rasterizer is slower than the ray caster (bench_render)
_AMBIENT = 0.35
_LIGHT = np.array([0.3, 0.5, 1.0]) / np.linalg.norm([0.3, 0.5, 1.0])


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


@lru_cache(maxsize=8)
def _camera_rays(width: int, height: int, hfov_deg: float) -> NDArray[np.float64]:
    """Camera-frame ray directions with z = 1, as the x and y rows, 2 x (pixels,
    row-major), set up once per camera.

    float32 values held in float64 (what every per-pose product promotes them to; the
    rays travel to the ray caster as float32), so each render does its float64
    arithmetic without converting them again.
    """
    k = intrinsics(width, height, hfov_deg)
    cols, rows = np.meshgrid(np.arange(width), np.arange(height))
    xy = np.stack([(cols - k[0, 2]) / k[0, 0], (rows - k[1, 2]) / k[1, 1]]).reshape(2, -1)
    flat = np.ascontiguousarray(xy.astype(np.float32), dtype=np.float64)
    flat.setflags(write=False)
    return flat


def _world_dirs(rot: NDArray[np.float64], cam_xy: NDArray[np.float64]) -> NDArray[np.float64]:
    """World ray directions (z-depth = ray parameter), 3 x N: row i is
    ``(rot[i, 0] * x + rot[i, 1] * y) + rot[i, 2] * 1`` in element-wise float64 operations
    only (no BLAS product, whose rounding depends on the CPU's kernel), computed in place."""
    dirs = np.empty((3, cam_xy.shape[1]))
    term = np.empty(cam_xy.shape[1])
    for i in range(3):
        np.multiply(cam_xy[0], rot[i, 0], out=dirs[i])
        np.multiply(cam_xy[1], rot[i, 1], out=term)
        dirs[i] += term
        dirs[i] += rot[i, 2]
    return dirs


def pose_rays(c2w: NDArray[np.float64], camera: Camera) -> tuple[NDArray[np.float64], NDArray[np.float32]]:
    """One pose's rays: world directions (3 x N, float64) and the ray caster's input
    (N x 6 float32: origin, direction), from the camera's rays set up once."""
    dirs = _world_dirs(c2w[:3, :3], _camera_rays(camera.width, camera.height, camera.hfov_deg))
    rays = np.empty((dirs.shape[1], 6), dtype=np.float32)
    rays[:, :3] = c2w[:3, 3]
    rays[:, 3:] = dirs.T
    return dirs, rays


class TriangleRenderer:
    """Renders a :class:`Triangles` mesh from any camera pose; build once, render many times.

    Box scenes come through :meth:`from_scene`; a mesh scene passes its own triangles.
    """

    def __init__(self, mesh: Triangles, picker: Picker = "raycast") -> None:
        if picker not in PICKERS:
            raise ValueError(f"picker must be one of {', '.join(PICKERS)}, got {picker!r}")
        self.picker = picker
        self._mesh = mesh
        self._raycaster: o3d.t.geometry.RaycastingScene | None = None
        self._raster: RasterPicker | None = None
        # Tables indexed by triangle id; the row after the last triangle stands for "no hit".
        self._tri_instance = np.append(mesh.instance, 0).astype(np.int32)
        self._tri_surface = np.append(mesh.surface, SURFACE_NONE).astype(np.int8)
        normals = mesh.unit_normals()
        # Two-sided Lambert with ambient: walls seen from either side are lit alike.
        shade = _AMBIENT + (1.0 - _AMBIENT) * np.abs(normals @ _LIGHT)
        lit = np.vstack([mesh.rgb.astype(np.float32) * shade[:, None], np.zeros((1, 3))])
        self._tri_rgb = np.clip(np.round(lit), 0, 255).astype(np.uint8)
        self._miss_row = mesh.count
        self.triangle_count = mesh.count
        self._plane_n, self._plane_c = triangle_planes(mesh.vertices, mesh.triangles)

    @classmethod
    def from_scene(cls, scene: Scene, picker: Picker = "raycast") -> TriangleRenderer:
        """The renderer of a box scene (floor slab, walls, lintels, object boxes)."""
        return cls(box_triangles(scene), picker)

    def with_picker(self, picker: Picker) -> TriangleRenderer:
        """The same mesh rendered with ``picker`` (``raycast`` or ``raster``), sharing its tables."""
        return self if picker == self.picker else TriangleRenderer(self._mesh, picker)

    def start(self) -> str:
        """Set the picker up now (a raster context is made and checked); what draws."""
        if self.picker == "raster":
            name = self._raster_picker().start()
            if "llvmpipe" in name and self.triangle_count > SOFTWARE_RASTER_TRIANGLES:
                log.warning(
                    "%d triangles drawn by Mesa's llvmpipe (no GPU): the ray caster is faster on a CPU for a mesh "
                    "this dense (a 1 M-triangle mesh: 210 against 31 ms a frame); pass --sim.renderer=raycast",
                    self.triangle_count,
                )
            return f"raster ({name})"
        self._scene()
        return "raycast (open3d)"

    def close(self) -> None:
        """Release a raster picker's GL context and thread (a raycaster needs nothing)."""
        if self._raster is not None:
            self._raster.close()
            self._raster = None

    def render(self, pose: Pose2D, camera: Camera) -> Frame:
        """RGB, depth, instance ids and surface kinds seen from ``pose``."""
        c2w = camera_to_world(pose, camera.height_m, camera.tilt_deg)
        if self.picker == "raster":
            dirs = _world_dirs(c2w[:3, :3], _camera_rays(camera.width, camera.height, camera.hfov_deg))
            tri = self._raster_picker().pick(world_to_camera(pose, camera.height_m, camera.tilt_deg), camera)
            return self.frame(tri, c2w, dirs, camera)
        dirs, rays = pose_rays(c2w, camera)
        return self.frame(self.hit_triangles(rays), c2w, dirs, camera)

    def hit_triangles(self, rays: NDArray[np.float32]) -> NDArray[np.int64]:
        """The triangle each ray (N x 6, origin and direction) hits; the miss row if none."""
        # One thread per cast: the sim serves its robots from a thread pool and episodes run side by side.
        import open3d as o3d

        hits = self._scene().cast_rays(o3d.core.Tensor.from_numpy(rays), nthreads=1)
        tri = hits["primitive_ids"].numpy().astype(np.int64)
        tri[~np.isfinite(hits["t_hit"].numpy())] = self._miss_row
        return np.asarray(tri, dtype=np.int64)

    def _scene(self) -> o3d.t.geometry.RaycastingScene:
        import open3d as o3d  # only the ray caster needs it (about 1.4 s to import)

        if self._raycaster is None:
            self._raycaster = o3d.t.geometry.RaycastingScene()
            self._raycaster.add_triangles(
                o3d.core.Tensor.from_numpy(self._mesh.vertices), o3d.core.Tensor.from_numpy(self._mesh.triangles)
            )
        return self._raycaster

    def _raster_picker(self) -> RasterPicker:
        if self._raster is None:
            self._raster = RasterPicker(self._mesh.vertices, self._mesh.triangles, self._miss_row)
        return self._raster

    def frame(
        self, tri: NDArray[np.int64], c2w: NDArray[np.float64], dirs: NDArray[np.float64], camera: Camera
    ) -> Frame:
        """The frame of the hit triangles ``tri`` of rays ``dirs`` from ``c2w``'s origin:
        plane depths, then the per-triangle colour, instance and surface gathered."""
        depth64 = self._plane_depth(tri, c2w[:3, 3], dirs)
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
            k=intrinsics(camera.width, camera.height, camera.hfov_deg),
            c2w=c2w,
        )

    def _plane_depth(
        self, tri: NDArray[np.int64], origin: NDArray[np.float64], dirs: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """Each ray's distance to its hit triangle's plane (inf or NaN for "no hit").

        The ray caster only says which triangle a ray hits; its t_hit differs in the last
        bits between CPU instruction sets (Embree's SIMD kernels), and the agents' maps
        bin depth points into cells, so one bit can move a cell and change an episode.
        The depth is ``(c - n . origin) / (n . dir)`` from the hit triangle's plane in
        IEEE-exact element-wise float64 operations, the same on every machine. The
        numerator depends on the triangle only: with fewer triangles than pixels it is
        computed per triangle and gathered (the same operations on the same values).
        """
        n = self._plane_n
        if n.shape[1] <= tri.size:
            numer = np.take(self._plane_c - _dot3(n, origin[:, None]), tri)
        else:
            numer = np.take(self._plane_c, tri) - _dot3(np.take(n, tri, axis=1), origin[:, None])
        nx, ny, nz = (np.take(n[i], tri) for i in range(3))
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.asarray(numer / ((nx * dirs[0] + ny * dirs[1]) + nz * dirs[2]))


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
