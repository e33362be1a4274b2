"""Frontiers of a half-explored two-room map."""

from __future__ import annotations

import numpy as np

from agents.mapping.floor_maps import FloorGrids
from agents.mapping.frontiers import (
    FrontierParams,
    backoff_viewpoints,
    cluster_cells,
    detect_frontiers,
    frontier_mask,
)
from commcp_runtime.geometry import Pose2D, camera_to_world, intrinsics
from commcp_runtime.grid import BoolArray, GridSpec
from tests.agents.mapping.boxworld import two_room_scene


def two_room_grids() -> tuple[GridSpec, BoolArray, BoolArray, BoolArray]:
    """Rooms x in [0, 5] and [5, 10], y in [0, 4], walls 0.1 m, door y in [1.5, 2.5] at
    x = 5. Everything inside is seen free; only the left room is explored."""
    spec = GridSpec.from_bounds(0.0, 0.0, 10.0, 4.0, margin=0.5)
    xy = spec.centres_xy(np.argwhere(np.ones(spec.shape_xy, dtype=bool))).reshape(spec.nx, spec.ny, 2)
    x, y = xy[..., 0], xy[..., 1]
    outer = (np.abs(x) < 0.06) | (np.abs(x - 10) < 0.06) | (np.abs(y) < 0.06) | (np.abs(y - 4) < 0.06)
    inside = (x > -0.06) & (x < 10.06) & (y > -0.06) & (y < 4.06)
    divider = (np.abs(x - 5) < 0.06) & ~((y > 1.5) & (y < 2.5))
    occupied = inside & (outer | divider)
    free = inside & ~occupied
    explored = (free | occupied) & (x < 4.96)
    return spec, free, explored, ~explored & ~occupied


def test_frontier_is_the_door_to_the_unexplored_room() -> None:
    spec, island, explored, unexplored = two_room_grids()
    # 9 door cells: no more than 10, so (as in EUC) each cell is a frontier of its own.
    frontiers = detect_frontiers(spec, island, explored, unexplored, robot_xy=(2.0, 2.0))
    assert 5 <= len(frontiers) <= 10
    for f in frontiers:
        assert abs(f.xy[0] - 4.9) < 0.11 and 1.5 < f.xy[1] < 2.5
        assert f.normal[0] > 0.9  # explored -> unexplored: into the right room
    clustered = detect_frontiers(
        spec, island, explored, unexplored, (2.0, 2.0), FrontierParams(cluster_when_more_than=0)
    )
    assert len(clustered) == 1
    f = clustered[0]
    assert f.size == len(frontiers) and abs(f.xy[1] - 2.0) < 0.11 and f.normal[0] > 0.99
    assert abs(f.viewpoint[0] - (f.xy[0] - 1.5)) < 0.11 and f.viewpoint[1] == f.xy[1]


def test_walls_next_to_explored_cells_are_not_frontiers() -> None:
    spec, island, explored, unexplored = two_room_grids()
    mask = frontier_mask(island, explored, unexplored, FrontierParams())
    cells = spec.centres_xy(np.argwhere(mask))
    assert ((cells[:, 1] > 1.5) & (cells[:, 1] < 2.5)).all()


def test_fully_explored_map_has_no_frontier() -> None:
    spec, island, _, unexplored = two_room_grids()
    everything = island | ~unexplored
    none = np.zeros_like(unexplored)
    assert detect_frontiers(spec, island, everything, none, robot_xy=(2.0, 2.0)) == []


def test_few_frontier_cells_are_each_a_frontier() -> None:
    mask = np.zeros((20, 20), dtype=bool)
    mask[3, 3] = mask[10, 10] = mask[10, 11] = True
    assert len(cluster_cells(mask, FrontierParams())) == 3
    mask[0:12, 0] = True  # 15 cells: cluster, and the lone (3, 3) is noise
    clusters = cluster_cells(mask, FrontierParams())
    assert sorted(len(c) for c in clusters) == [2, 12]


def test_raycast_exploration_of_left_room_leaves_frontier_at_door() -> None:
    scene = two_room_scene()
    spec = GridSpec.from_bounds(*scene.bounds, margin=0.5)
    grids = FloorGrids(spec, start_xy=(2.5, 2.0))
    k = intrinsics(320, 240, 120.0)
    for x in (0.8, 2.0, 3.2, 4.2):
        for y in (0.8, 2.0, 3.2):
            for yaw in np.linspace(0.0, 2 * np.pi, 8, endpoint=False):
                c2w = camera_to_world(Pose2D(x, y, float(yaw)), 1.5, -30.0)
                grids.integrate(scene.render_depth(k, c2w, 320, 240), k, c2w)
    island = grids.island((2.5, 2.0))
    frontiers = detect_frontiers(spec, island, grids.explored, grids.unexplored(), (2.5, 2.0))
    assert frontiers
    door = np.array([5.0, 2.0])
    # Room A is explored and the views from x = 4.2 reached through the door: every
    # frontier lies on the explored bulge just beyond the door, none in room A or deep in B.
    for f in frontiers:
        assert f.xy[0] > 5.0 and np.linalg.norm(np.array(f.xy) - door) < 1.8, f
    assert max(f.normal[0] for f in frontiers) > 0.5


def test_viewpoint_stays_on_the_island() -> None:
    spec = GridSpec.from_bounds(0.0, 0.0, 5.0, 5.0)
    island = spec.zeros_xy(np.bool_)
    island[10:30, 20] = True  # a 2 m corridor along x at y = 2.05
    points = spec.centres_xy(np.array([[12, 20], [12, 20], [12, 20]]))
    normals = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0]])
    views = backoff_viewpoints(spec, island, points, normals, 1.5)
    np.testing.assert_allclose(views[0], spec.centres_xy(np.array([10, 20])))  # corridor end
    np.testing.assert_allclose(views[1], spec.centres_xy(np.array([27, 20])))  # full 1.5 m
    np.testing.assert_allclose(views[2], points[2])  # off the corridor at once: stays put


def test_a_straight_edge_at_any_angle_is_one_frontier() -> None:
    """Along an edge between the axis and the diagonal the cells with 3-4 unexplored
    neighbours alternate with cells that have 2, up to √5 cells apart: clustered at √2
    (8-connectivity) the edge falls apart into pieces and lone cells dropped as noise."""
    spec = GridSpec.from_bounds(0.0, 0.0, 8.0, 8.0)
    ii, jj = np.meshgrid(np.arange(spec.nx), np.arange(spec.ny), indexing="ij")
    island = np.ones(spec.shape_xy, dtype=bool)
    for deg in (0.0, 10.0, 26.6, 45.0, 63.4, 80.0):
        a = np.radians(deg)
        explored = (ii - spec.nx / 2) * np.cos(a) + (jj - spec.ny / 2) * np.sin(a) + 0.3 <= 0
        frontiers = detect_frontiers(spec, island, explored, ~explored, (2.0, 2.0))
        assert len(frontiers) == 1 and frontiers[0].size > 20, (deg, [f.size for f in frontiers])
