"""TSDF fusion of depth frames with open3d's ``VoxelBlockGrid`` (CPU).

Why the TSDF is not where the planner reads its maps from: EUC derives its explored and
occupied floor-plan grids by reading its dense TSDF volume back every step. With open3d's
sparse voxel blocks, integrating a 640x480 frame costs about 7 ms but reading voxels back
costs 12-19 ms (REFERENCE §8), more than the integration itself, and it grows with the
map. The 2D grids of :mod:`agents.mapping.floor_maps` are therefore kept up to date
from each frame's back-projected depth points directly (a few ms), and this volume is kept
for what really needs fused 3D geometry: an on-demand mesh or point cloud for
visualisation and offline inspection. Nothing in the per-step planning path reads it.
"""

from __future__ import annotations

import numpy as np
import open3d as o3d
import open3d.core as o3c
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


class TsdfVolume:
    """A sparse TSDF (attributes ``tsdf`` and ``weight``) in world coordinates."""

    def __init__(
        self,
        voxel_size: float = 0.1,
        trunc_voxels: float = 5.0,
        depth_max_m: float = 10.0,
        block_resolution: int = 8,
        block_count: int = 10_000,
    ) -> None:
        self.voxel_size = voxel_size
        self.trunc_m = trunc_voxels * voxel_size
        self.depth_max_m = depth_max_m
        self._device = o3c.Device("CPU:0")
        # block_count is only the initial hash-map capacity; open3d grows it on the CPU.
        self._vbg = o3d.t.geometry.VoxelBlockGrid(
            attr_names=("tsdf", "weight"),
            attr_dtypes=(o3c.float32, o3c.float32),
            attr_channels=(o3c.SizeVector([1]), o3c.SizeVector([1])),
            voxel_size=voxel_size,
            block_resolution=block_resolution,
            block_count=block_count,
            device=self._device,
        )
        self.frames = 0

    def integrate(self, depth: NDArray[np.float32], k: FloatArray, c2w: FloatArray) -> None:
        """Fuse one z-depth image (metres, 0 = no hit) taken by a camera with intrinsics
        ``k`` and camera-to-world transform ``c2w`` (geometry.py conventions)."""
        image = o3d.t.geometry.Image(o3c.Tensor.from_numpy(np.ascontiguousarray(depth, dtype=np.float32)))
        intrinsic = o3c.Tensor.from_numpy(np.ascontiguousarray(k, dtype=np.float64))
        extrinsic = o3c.Tensor.from_numpy(np.ascontiguousarray(np.linalg.inv(c2w)))
        blocks = self._vbg.compute_unique_block_coordinates(
            image, intrinsic, extrinsic, 1.0, self.depth_max_m, self.trunc_m
        )
        self._vbg.integrate(blocks, image, intrinsic, extrinsic, 1.0, self.depth_max_m, self.trunc_m)
        self.frames += 1

    @property
    def block_count(self) -> int:
        """Number of allocated voxel blocks (a measure of the mapped volume)."""
        return int(self._vbg.hashmap().size())

    def mesh(self, min_weight: float = 1.0) -> o3d.t.geometry.TriangleMesh:
        """Marching-cubes surface of voxels observed with at least ``min_weight`` total
        weight (an empty mesh when there are none). Reads the whole volume: for
        visualisation only."""
        try:
            # open3d keeps voxels with weight strictly above the threshold.
            return self._vbg.extract_triangle_mesh(weight_threshold=min_weight - 1e-3)
        except RuntimeError:
            # open3d 0.20 raises instead of returning an empty mesh when nothing passes.
            return o3d.t.geometry.TriangleMesh()

    def surface_points(self, min_weight: float = 1.0) -> FloatArray:
        """Centres (N x 3, world) of observed voxels within one voxel of the surface.

        Read back from the voxel blocks directly: open3d 0.20's ``extract_point_cloud``
        fails on grids without a colour attribute.
        """
        if self.frames == 0:
            return np.zeros((0, 3))
        coords, index = self._vbg.voxel_coordinates_and_flattened_indices()
        flat = index.numpy().reshape(-1)
        tsdf = self._vbg.attribute("tsdf").numpy().reshape(-1)[flat]
        weight = self._vbg.attribute("weight").numpy().reshape(-1)[flat]
        # The stored TSDF is the signed distance divided by the truncation distance.
        near = (weight >= min_weight) & (np.abs(tsdf) * self.trunc_m < self.voxel_size)
        return np.asarray(coords.numpy()[near], dtype=np.float64)
