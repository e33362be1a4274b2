"""The renderer's per-pose arithmetic as it was before its rays were set up once per
camera in float64 and its plane numerators computed per triangle: kept only here, as the
reference the renderer's frames must equal bit for bit."""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import open3d as o3d
from numpy.typing import NDArray

from commcp_runtime.geometry import Pose2D, camera_to_world, intrinsics
from sim_host.render import Camera, Frame, TriangleRenderer, _dot3


@lru_cache(maxsize=8)
def _camera_rays(width: int, height: int, hfov_deg: float) -> NDArray[np.float32]:
    k = intrinsics(width, height, hfov_deg)
    cols, rows = np.meshgrid(np.arange(width), np.arange(height))
    dirs = np.stack(
        [(cols - k[0, 2]) / k[0, 0], (rows - k[1, 2]) / k[1, 1], np.ones_like(cols, dtype=np.float64)], axis=-1
    )
    return np.ascontiguousarray(dirs.reshape(-1, 3).T, dtype=np.float32)


def render(r: TriangleRenderer, pose: Pose2D, camera: Camera) -> Frame:
    c2w = camera_to_world(pose, camera.height_m, camera.tilt_deg)
    dirs, rays = pose_rays(c2w, camera)
    hits = r._scene().cast_rays(o3d.core.Tensor.from_numpy(rays), nthreads=1)
    tri = hits["primitive_ids"].numpy().astype(np.int64)
    tri[~np.isfinite(hits["t_hit"].numpy())] = r._miss_row
    return frame(r, tri, c2w, dirs, camera)


def pose_rays(c2w: NDArray[np.float64], camera: Camera) -> tuple[NDArray[np.float64], NDArray[np.float32]]:
    cam_dirs = _camera_rays(camera.width, camera.height, camera.hfov_deg)
    origin, rot = c2w[:3, 3], c2w[:3, :3]
    dirs = np.stack([rot[i, 0] * cam_dirs[0] + rot[i, 1] * cam_dirs[1] + rot[i, 2] for i in range(3)])
    rays = np.empty((cam_dirs.shape[1], 6), dtype=np.float32)
    rays[:, :3] = origin
    rays[:, 3:] = dirs.T
    return dirs, rays


def frame(
    r: TriangleRenderer, tri: NDArray[np.int64], c2w: NDArray[np.float64], dirs: NDArray[np.float64], camera: Camera
) -> Frame:
    origin = c2w[:3, 3]
    n = r._plane_n[:, tri]
    with np.errstate(divide="ignore", invalid="ignore"):
        depth64 = (r._plane_c[tri] - _dot3(n, origin[:, None])) / _dot3(n, dirs)
    miss = ~((depth64 > 0.0) & (depth64 <= camera.max_depth_m))
    depth = depth64.astype(np.float32)
    depth[miss] = 0.0
    tri[miss] = r._miss_row
    shape = (camera.height, camera.width)
    return Frame(
        rgb=np.take(r._tri_rgb, tri, axis=0).reshape(*shape, 3),
        depth=depth.reshape(shape),
        instance_ids=np.take(r._tri_instance, tri).reshape(shape),
        surface=np.take(r._tri_surface, tri).reshape(shape),
        k=intrinsics(camera.width, camera.height, camera.hfov_deg),
        c2w=c2w,
    )


def world_dirs(pose: Pose2D, camera: Camera) -> NDArray[np.float64]:
    """The earlier float64 world ray directions, 3 x N."""
    return pose_rays(camera_to_world(pose, camera.height_m, camera.tilt_deg), camera)[0]


def plane_depth(
    r: TriangleRenderer, tri: NDArray[np.int64], origin: NDArray[np.float64], dirs: NDArray[np.float64]
) -> NDArray[np.float64]:
    """The earlier float64 depth along each ray to its triangle's plane."""
    n = r._plane_n[:, tri]
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.asarray((r._plane_c[tri] - _dot3(n, origin[:, None])) / _dot3(n, dirs))
