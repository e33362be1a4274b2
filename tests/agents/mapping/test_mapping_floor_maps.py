"""Floor grids and TSDF from raycast depth of a real box scene."""

from __future__ import annotations

import numpy as np
import pytest

from agents.mapping.floor_maps import FloorGrids, GridParams, depth_points
from agents.mapping.tsdf import TsdfVolume
from commcp_runtime.geometry import Pose2D, backproject, camera_to_world, intrinsics
from commcp_runtime.grid import GridSpec
from tests.agents.mapping.boxworld import Box, BoxScene, two_room_scene

W, H, HFOV, CAM_H, TILT = 320, 240, 120.0, 1.5, -30.0


def wall_scene() -> BoxScene:
    """A floor and one wall across x = 3 (3.0 to 3.1), 6 m wide."""
    boxes = [Box(-1.0, -1.0, -0.1, 6.0, 5.0, 0.0), Box(3.0, -1.0, 0.0, 3.1, 5.0, 2.5)]
    return BoxScene(boxes, (-1.0, -1.0, 6.0, 5.0))


def frame(scene: BoxScene, pose: Pose2D) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    k = intrinsics(W, H, HFOV)
    c2w = camera_to_world(pose, CAM_H, TILT)
    return scene.render_depth(k, c2w, W, H), k, c2w


def test_depth_points_match_geometry_backproject() -> None:
    depth, k, c2w = frame(wall_scene(), Pose2D(1.0, 2.0, 0.3))
    np.testing.assert_allclose(depth_points(depth, k, c2w), backproject(depth, k, c2w), atol=1e-9)


def test_wall_frame_marks_wall_occupied_and_floor_free() -> None:
    scene = wall_scene()
    spec = GridSpec.from_bounds(*scene.bounds)
    grids = FloorGrids(spec, start_xy=(1.0, 2.0))
    grids.integrate(*frame(scene, Pose2D(1.0, 2.0, 0.0)))
    for y in (1.5, 2.0, 2.5):
        assert grids.occupied[spec.index_xy(3.05, y)], y
        for x in (1.6, 2.0, 2.4):  # floor just ahead, inside the narrowed view
            assert grids.free()[spec.index_xy(x, y)] and grids.explored[spec.index_xy(x, y)]
    behind = spec.index_xy(3.6, 2.0)
    assert not grids.free()[behind] and not grids.explored[behind]
    # Only the narrowed view counts as explored: the floor by the wall is seen, not explored.
    assert grids.free()[spec.index_xy(2.85, 2.0)] and not grids.explored[spec.index_xy(2.85, 2.0)]


def test_island_stops_at_walls_and_includes_start_disc() -> None:
    scene = two_room_scene()
    spec = GridSpec.from_bounds(*scene.bounds, margin=0.5)
    grids = FloorGrids(spec, start_xy=(2.5, 2.0))
    for yaw in np.linspace(0.0, 2 * np.pi, 8, endpoint=False):
        grids.integrate(*frame(scene, Pose2D(2.5, 2.0, float(yaw))))
    island = grids.island((2.5, 2.0))
    assert island[spec.index_xy(2.5, 2.0)]  # under the robot: the forced-free start disc
    assert island[spec.index_xy(6.5, 2.0)]  # the other room, seen through the door
    assert not island[spec.index_xy(5.0, 1.0)]  # the dividing wall beside the door
    assert not island[spec.index_xy(5.0, 3.0)]
    assert not island[spec.index_xy(-0.3, 2.0)]  # outside the outer wall


def test_island_is_empty_far_from_anything_navigable() -> None:
    spec = GridSpec.from_bounds(0.0, 0.0, 10.0, 10.0)
    grids = FloorGrids(spec, start_xy=(1.0, 1.0), params=GridParams(seed_search_m=1.0))
    assert grids.island((1.0, 1.0)).sum() > 0
    assert grids.island((8.0, 8.0)).sum() == 0


def test_tsdf_surface_lies_on_the_wall() -> None:
    tsdf = TsdfVolume()
    assert tsdf.surface_points().shape == (0, 3)
    tsdf.integrate(*frame(wall_scene(), Pose2D(1.0, 2.0, 0.0)))
    pts = tsdf.surface_points()
    assert tsdf.block_count > 0 and len(pts) > 100
    upright = pts[(pts[:, 2] > 0.3) & (pts[:, 2] < 2.0)]
    assert len(upright) > 50
    assert np.median(upright[:, 0]) == pytest.approx(3.0, abs=0.1)


def test_tsdf_mesh_keeps_only_voxels_seen_often_enough() -> None:
    tsdf = TsdfVolume()
    tsdf.integrate(*frame(wall_scene(), Pose2D(1.0, 2.0, 0.0)))
    assert len(tsdf.mesh().vertex.positions) > 100
    assert tsdf.mesh(min_weight=5.0).is_empty()
