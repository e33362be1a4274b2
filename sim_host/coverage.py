"""How much of the reachable floor each robot has seen (the sim host knows the world).

Every observation the sim serves is a depth frame; its floor points (|z| below
``FLOOR_MAX_Z``, the agents' floor rule) are binned on the world's navigation grid. A
robot's *coverage* is the share of the floor cells reachable from its start (the
navigation grid's free cells, i.e. where the robot can stand) that any of its frames saw
as floor. The team's coverage is the union of the robots' seen cells over the union of
their reachable cells (what a team that shared maps would know).

This is measurement only: nothing of it reaches the agents.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from commcp_runtime.geometry import Pose2D, backproject, camera_to_world, intrinsics
from sim_host.render import Camera
from sim_host.sources import Navigation

FLOOR_MAX_Z = 0.1
STRIDE = 2  # every 2nd pixel each way: 160 x 120 samples of a 320 x 240 frame


class FloorCoverage:
    """Per robot, the reachable floor cells its frames have seen."""

    def __init__(self, nav: Navigation, camera: Camera, starts: dict[str, Pose2D]) -> None:
        self.nav, self.camera = nav, camera
        k = intrinsics(camera.width, camera.height, camera.hfov_deg)
        k[:2] /= STRIDE  # pixel (STRIDE * c, STRIDE * r) of the frame is (c, r) of the subsample
        self._k = k
        self.reachable = {rid: nav.reachable_from(p.x, p.y) for rid, p in starts.items()}
        self.seen = {rid: np.zeros_like(nav.free) for rid in starts}

    def observe(self, rid: str, pose: Pose2D, depth: NDArray[np.float32]) -> None:
        """Mark the floor cells that ``depth``, taken at ``pose``, saw."""
        sub = np.ascontiguousarray(depth[::STRIDE, ::STRIDE])
        c2w = camera_to_world(pose, self.camera.height_m, self.camera.tilt_deg)
        pts = backproject(sub, self._k, c2w)
        floor = pts[np.abs(pts[:, 2]) < FLOOR_MAX_Z]
        spec = self.nav.spec
        col = np.floor((floor[:, 0] - spec.x0) / spec.cell).astype(np.int64)
        row = np.floor((floor[:, 1] - spec.y0) / spec.cell).astype(np.int64)
        rows, cols = self.nav.free.shape
        ok = (row >= 0) & (row < rows) & (col >= 0) & (col < cols)
        self.seen[rid][row[ok], col[ok]] = True

    def robot(self, rid: str) -> float:
        """The share of ``rid``'s reachable floor it has seen (0..1)."""
        return _share(self.seen[rid], self.reachable[rid])

    def team(self) -> float:
        """The share of the robots' reachable floor (union) any of them has seen."""
        if not self.seen:
            return 0.0
        seen = np.logical_or.reduce(list(self.seen.values()))
        reachable = np.logical_or.reduce(list(self.reachable.values()))
        return _share(seen, reachable)

    def unseen(self, rid: str) -> NDArray[np.bool_]:
        """``rid``'s reachable floor cells none of its frames saw (row-major, as ``nav.free``)."""
        return np.asarray(self.reachable[rid] & ~self.seen[rid], dtype=bool)


def _share(seen: NDArray[np.bool_], reachable: NDArray[np.bool_]) -> float:
    total = int(reachable.sum())
    return float((seen & reachable).sum()) / total if total else 1.0
