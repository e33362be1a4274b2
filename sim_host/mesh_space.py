"""Free space of a mesh scene, derived from its triangles: the floor height, the navigable
floor cells, the obstacles, and the floor area (what T_max is computed from).

Only the lowest storey counts: the floor is the lowest height holding at least a fifth of
the largest upward-facing area (:func:`floor_height`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import open3d as o3d
from numpy.typing import NDArray

from commcp_runtime.errors import CommCPError
from commcp_runtime.grid import GridSpec
from sim_host.triangles import Triangles
from sim_host.world import occupancy


@dataclass(frozen=True)
class FreeSpace:
    """A mesh's floor lattice: ``floor`` cells (the floor seen from above, nothing on it),
    ``blocked`` cells (any surface from ``step_m`` to ``clearance_m`` above the floor) and
    ``free`` = floor minus blocked inflated by the robot radius (where the robot may be)."""

    spec: GridSpec
    floor: NDArray[np.bool_]
    blocked: NDArray[np.bool_]
    free: NDArray[np.bool_]
    robot_radius: float
    floor_z: float

    @property
    def area_m2(self) -> float:
        """The navigable floor: floor cells clear of obstacles, before the robot's
        inflation, times the cell area."""
        cells = int((self.floor & ~self.blocked).sum())
        return round(cells * self.spec.cell**2, 3)


def floor_height(mesh: Triangles, bin_m: float = 0.05) -> float:
    """The lowest height holding at least a fifth of the largest upward-facing area."""
    tri = mesh.vertices[mesh.triangles].astype(np.float64)
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area = np.linalg.norm(cross, axis=1) / 2.0
    up = cross[:, 2] > 0.9 * np.maximum(2.0 * area, 1e-12)
    if not up.any():
        raise CommCPError("the mesh has no upward-facing (floor) triangles")
    z = tri[up, :, 2].mean(axis=1)
    bins = np.floor((z - z.min()) / bin_m).astype(int)
    weight = np.bincount(bins, weights=area[up])
    first = int(np.flatnonzero(weight >= 0.2 * weight.max())[0])
    return float(np.median(z[bins == first]))


def surface_points(mesh: Triangles, spacing: float) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Points on every face on a barycentric lattice no coarser than ``spacing``, with the
    face each belongs to."""
    tri = mesh.vertices[mesh.triangles].astype(np.float64)
    edge = np.max(np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2), axis=1)
    steps = np.clip(np.ceil(edge / spacing), 1, 256).astype(int)
    points, owners = [], []
    for k in np.unique(steps):
        idx = np.flatnonzero(steps == k)
        i, j = np.meshgrid(np.arange(k + 1), np.arange(k + 1), indexing="ij")
        keep = i + j <= k
        bary = np.stack([i[keep], j[keep], k - i[keep] - j[keep]], axis=1) / k
        points.append(np.einsum("pk,tkd->tpd", bary, tri[idx]).reshape(-1, 3))
        owners.append(np.repeat(idx, len(bary)))
    return np.concatenate(points), np.concatenate(owners)


def free_space(
    mesh: Triangles,
    bounds: tuple[float, float, float, float],
    cell: float = 0.1,
    robot_radius: float = 0.2,
    step_m: float = 0.1,
    clearance_m: float = 1.6,
) -> FreeSpace:
    """The mesh's floor lattice over ``bounds``.

    A cell is floor when a ray cast down from ``clearance_m`` above the floor through its
    centre first meets an upward face within ``step_m`` of the floor height. Obstacles
    are cells where that ray meets anything else first (furniture, the inside of a closed
    object) and cells holding any surface point from ``step_m`` to ``clearance_m`` above
    the floor (walls at any angle and other thin vertical surfaces the ray would slip past).
    """
    floor_z = floor_height(mesh)
    spec = GridSpec.covering(bounds, cell, margin=cell)
    first_floor, first_other = _downward_hits(mesh, spec, floor_z, step_m, clearance_m)
    points, _ = surface_points(mesh, cell / 2.0)
    height = points[:, 2] - floor_z
    blocked = _cells(spec, points[(height >= step_m) & (height <= clearance_m)]) | first_other
    free = first_floor & ~occupancy.inflate(blocked, robot_radius, cell)
    return FreeSpace(spec, first_floor, blocked, free, robot_radius, floor_z)


def _downward_hits(
    mesh: Triangles, spec: GridSpec, floor_z: float, step_m: float, clearance_m: float
) -> tuple[occupancy.BoolGrid, occupancy.BoolGrid]:
    """Per cell: the downward ray's first hit is floor / is something else."""
    xs, ys = spec.centres()
    gx, gy = np.meshgrid(xs, ys)
    rays = np.zeros((gx.size, 6), dtype=np.float32)
    rays[:, 0], rays[:, 1] = gx.reshape(-1), gy.reshape(-1)
    rays[:, 2], rays[:, 5] = floor_z + clearance_m, -1.0
    caster = o3d.t.geometry.RaycastingScene()
    caster.add_triangles(o3d.core.Tensor.from_numpy(mesh.vertices), o3d.core.Tensor.from_numpy(mesh.triangles))
    hits = caster.cast_rays(o3d.core.Tensor.from_numpy(rays), nthreads=1)
    t = hits["t_hit"].numpy().reshape(gx.shape)
    normal_z = hits["primitive_normals"].numpy()[:, 2].reshape(gx.shape)
    hit = np.isfinite(t)
    floor = hit & (np.abs(clearance_m - t) < step_m) & (normal_z > 0.9)
    return floor, hit & ~floor


def _cells(spec: GridSpec, points: NDArray[np.float64]) -> occupancy.BoolGrid:
    """The image-order cells holding at least one of the points."""
    out = spec.zeros_rc(np.bool_)
    cells = spec.cells_rc(points)
    ok = spec.in_bounds_rc(cells)
    out[cells[ok, 0], cells[ok, 1]] = True
    return out
