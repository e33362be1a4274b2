"""Floor-plan grids kept up to date from each depth frame: explored, free, occupied, and
the navigable island that contains the robot.

EUC reads these off its TSDF every step; here they come from the frame's back-projected
depth points directly, which is much cheaper (see :mod:`agents.mapping.tsdf`).

* Occupied: a cell holding any point between ``floor_max_z`` and ``obstacle_max_z``
  (ceilings above are ignored). Once occupied a cell stays occupied.
* Free: a cell where a floor point (|z| < ``floor_max_z``) was seen and that is not
  occupied. This mirrors EUC's rule (free where the TSDF at 0.4 m is positive and the
  lowest layer negative): free space must have been observed as floor.
* Explored: EUC's narrowed view (the top 60 % of rows and 25 % of columns on each side
  dropped, so only the floor just ahead counts); every cell that a 2D ray from the camera
  to a narrowed-view point crosses, up to ``explored_range_m``, is explored.
* Navigable: free, plus the 1.0 m disc around the start (EUC forces it free because the
  robot has not yet seen the floor under itself; unlike EUC, cells seen occupied stay
  out), closed with a 0.4 m-diameter disc (fills small unobserved holes; occupied cells
  are removed again afterwards so thin walls are never bridged).
* Island: the 4-connected navigable component containing the robot (4-connectivity, so
  the robot cannot slip through diagonal gaps in a wall).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from agents.mapping.discs import disc_mask
from commcp_runtime.grid import BoolArray, FloatArray, GridSpec

_FOUR_CONNECTED = ndimage.generate_binary_structure(2, 1)


@dataclass(frozen=True)
class GridParams:
    floor_max_z: float = 0.1
    obstacle_max_z: float = 1.8
    explored_drop_top: float = 0.6
    explored_drop_side: float = 0.25
    explored_range_m: float = 3.0
    start_free_radius_m: float = 1.0
    closing_diameter_m: float = 0.4
    # Frames are subsampled to about this many pixels across (every n-th pixel) before
    # projecting: with a 120° hfov a 320-pixel row still has one sample per 0.1 m cell at
    # 5 m, and a 640x480 frame would cost four times as much for no new cells.
    occupancy_width_px: int = 320
    # The narrowed view sees the floor 0.2-1.5 m ahead, where even 160 pixels across give
    # several samples per cell; rays are deduplicated by end cell anyway.
    explored_width_px: int = 160
    # How far from the robot's cell the island seed may be searched when the robot
    # stands on a cell not (yet) known to be navigable.
    seed_search_m: float = 1.0


def depth_points(
    depth: NDArray[np.float32],
    k: FloatArray,
    c2w: FloatArray,
    stride: int = 1,
    window: tuple[int, int] = (0, 0),
) -> FloatArray:
    """World points (N x 3) of every ``stride``-th pixel with a positive depth, skipping the
    first ``window[0]`` rows and ``window[1]`` columns on each side (EUC's narrowed view).

    Same maths as :func:`commcp_runtime.geometry.backproject` (to rounding), arranged as
    ``z * (R @ (xn, yn, 1)) + t``: the per-pixel ray direction in world axes is one broadcast
    sum of a per-column and a per-row term, so a whole frame costs a few array passes.
    """
    h, w = depth.shape
    top, side = window
    sub = depth[top::stride, side : w - side : stride]
    xn = (np.arange(side, w - side, stride) - k[0, 2]) / k[0, 0]
    yn = (np.arange(top, h, stride) - k[1, 2]) / k[1, 1]
    valid = sub > 0
    z = sub[valid].astype(np.float64)
    r, t = c2w[:3, :3], c2w[:3, 3]
    # Written out rather than as an (N x 3) @ (3 x 3) product: BLAS threads gain nothing
    # on a 3x3 and slow down badly when the cores are shared.
    out = np.empty((3, len(z)))
    for row in range(3):
        direction = (r[row, 0] * xn)[None, :] + (r[row, 1] * yn + r[row, 2])[:, None]
        np.multiply(direction[valid], z, out=out[row])
        out[row] += t[row]
    return out.T


def _stride(depth: NDArray[np.float32], width_px: int) -> int:
    width: int = depth.shape[1]
    return max(1, round(width / max(1, width_px)))


def ray_cells(spec: GridSpec, origin_xy: FloatArray, ends_xy: FloatArray, max_range_m: float) -> NDArray[np.int64]:
    """Flat indices of the in-bounds cells crossed by 2D segments from ``origin_xy`` to
    each end (clipped to ``max_range_m``). Segments are deduplicated by end cell first,
    which keeps this cheap for whole depth frames."""
    d = ends_xy - origin_xy
    dist = np.linalg.norm(d, axis=1)
    scale = np.minimum(1.0, max_range_m / np.maximum(dist, 1e-9))
    ends = origin_xy + d * scale[:, None]
    end_cells = spec.cells_xy(ends)
    end_cells = end_cells[spec.in_bounds_xy(end_cells)]
    if len(end_cells) == 0:
        return np.zeros(0, dtype=np.int64)
    uniq = np.unique(spec.flat_xy(end_cells))
    centres = spec.centres_xy(spec.unflat_xy(uniq))
    longest = float(np.max(np.linalg.norm(centres - origin_xy, axis=1)))
    # Half-cell steps: a segment cannot skip a cell it crosses by more than a corner.
    steps = max(2, math.ceil(longest / (0.5 * spec.cell)) + 1)
    t = np.linspace(0.0, 1.0, steps)
    samples = origin_xy + (centres - origin_xy)[:, None, :] * t[None, :, None]
    cells = spec.cells_xy(samples.reshape(-1, 2))
    return spec.flat_xy(cells[spec.in_bounds_xy(cells)])


class FloorGrids:
    """The per-agent 2D map state. Keep one instance per agent for the whole episode."""

    def __init__(self, spec: GridSpec, start_xy: tuple[float, float], params: GridParams | None = None) -> None:
        self.spec = spec
        self.params = params or GridParams()
        self.start_xy = start_xy
        self.explored: BoolArray = spec.zeros_xy(np.bool_)
        self.floor_seen: BoolArray = spec.zeros_xy(np.bool_)
        self.occupied: BoolArray = spec.zeros_xy(np.bool_)
        self._start_disc = disc_mask(spec, *start_xy, self.params.start_free_radius_m)

    def integrate(self, depth: NDArray[np.float32], k: FloatArray, c2w: FloatArray) -> None:
        """Update explored / floor / occupied cells from one depth frame."""
        self._mark_occupancy(depth, k, c2w)
        self._mark_explored(depth, k, c2w)

    def _mark_occupancy(self, depth: NDArray[np.float32], k: FloatArray, c2w: FloatArray) -> None:
        p = self.params
        pts = depth_points(depth, k, c2w, _stride(depth, p.occupancy_width_px))
        z = pts[:, 2]
        flat, inside = self._cells(pts)
        floor = (np.abs(z) < p.floor_max_z) & inside
        obstacle = (z >= p.floor_max_z) & (z <= p.obstacle_max_z) & inside
        self.floor_seen.reshape(-1)[flat[floor]] = True
        self.occupied.reshape(-1)[flat[obstacle]] = True

    def _mark_explored(self, depth: NDArray[np.float32], k: FloatArray, c2w: FloatArray) -> None:
        p = self.params
        h, w = depth.shape
        window = (int(h * p.explored_drop_top), int(w * p.explored_drop_side))
        pts = depth_points(depth, k, c2w, _stride(depth, p.explored_width_px), window)
        if len(pts) == 0:
            return
        flat = ray_cells(self.spec, c2w[:2, 3], pts[:, :2], p.explored_range_m)
        self.explored.reshape(-1)[flat] = True

    def _cells(self, pts: FloatArray) -> tuple[NDArray[np.int64], BoolArray]:
        """Each point's flat cell index and whether it lies on the grid (computed once per frame)."""
        cells = self.spec.cells_xy(pts)
        return self.spec.flat_xy(cells), self.spec.in_bounds_xy(cells)

    def free(self) -> BoolArray:
        """Observed floor that is not occupied."""
        return self.floor_seen & ~self.occupied

    def unexplored(self) -> BoolArray:
        """Neither explored nor known occupied: a wall seen from afar is known, and the
        free cells beside it are not a frontier just because the narrowed view missed it."""
        return ~self.explored & ~self.occupied

    def navigable(self) -> BoolArray:
        """Free plus the start disc, closed with a 0.4 m disc, minus occupied cells."""
        base = self.free() | (self._start_disc & ~self.occupied)
        radius = max(1, round(self.params.closing_diameter_m / (2 * self.spec.cell)))
        yy, xx = np.mgrid[-radius : radius + 1, -radius : radius + 1]
        closed: BoolArray = np.asarray(ndimage.binary_closing(base, structure=xx**2 + yy**2 <= radius**2), dtype=bool)
        return (closed | base) & ~self.occupied

    def island(self, robot_xy: tuple[float, float], navigable: BoolArray | None = None) -> BoolArray:
        """The 4-connected navigable component holding the robot (empty when no navigable
        cell lies within ``seed_search_m`` of it)."""
        nav = self.navigable() if navigable is None else navigable
        seed = nearest_true(self.spec, nav, robot_xy, self.params.seed_search_m)
        if seed is None:
            return self.spec.zeros_xy(np.bool_)
        labels, _ = ndimage.label(nav, structure=_FOUR_CONNECTED)
        return np.asarray(labels == labels[seed], dtype=bool)


def nearest_true(spec: GridSpec, mask: BoolArray, xy: tuple[float, float], max_dist_m: float) -> tuple[int, int] | None:
    """The cell of ``mask`` nearest to ``xy`` within ``max_dist_m``, or None."""
    i, j = spec.index_xy(*xy)
    if mask[i, j]:
        return (i, j)
    r = spec.whole_cells(max_dist_m)
    i0, j0 = max(0, i - r), max(0, j - r)
    window = mask[i0 : i + r + 1, j0 : j + r + 1]
    ii, jj = np.nonzero(window)
    if len(ii) == 0:
        return None
    d2 = (ii + i0 - i) ** 2 + (jj + j0 - j) ** 2
    best = int(np.argmin(d2))
    if d2[best] > r * r:
        return None
    return (int(ii[best] + i0), int(jj[best] + j0))
