"""Navigation: free-space grid, collision-free shortest paths, truncated moves."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from commcp_runtime.geometry import Pose2D
from sim_host.navigation import NavGrid, path_length
from sim_host.world import generate_scene
from sim_host.world.model import Scene
from tests.sim_host.conftest import box, two_rooms


def _assert_path_free(nav: NavGrid, path: tuple[tuple[float, float], ...]) -> None:
    for a, b in itertools.pairwise(path):
        assert nav.segment_free(a, b), (a, b)


def test_walls_blocked_door_open(empty_two_rooms: Scene) -> None:
    nav = NavGrid.from_scene(empty_two_rooms)
    assert not nav.is_free(5.0, 3.0)  # the dividing wall
    assert not nav.is_free(5.2, 3.0)  # within the robot radius of it
    assert nav.is_free(5.0, 1.0)  # the doorway
    assert not nav.is_free(0.1, 2.0)  # too close to the outer wall
    assert not nav.is_free(-1.0, 2.0) and not nav.is_free(11.0, 2.0)  # outside


def test_path_through_door(empty_two_rooms: Scene) -> None:
    nav = NavGrid.from_scene(empty_two_rooms)
    result = nav.move(Pose2D(2.0, 3.0, 0.0), (8.0, 3.0), 1.0, max_step_m=100.0)
    assert result.reached and not result.blocked
    assert result.pose == Pose2D(8.0, 3.0, 1.0)
    _assert_path_free(nav, result.path)
    crossing = [p for p in result.path if 4.5 < p[0] < 5.5]
    assert crossing and all(0.55 < p[1] < 1.45 for p in crossing)
    # Through the door at y = 1: about 2 * hypot(3, 2) = 7.2 m, far above the 6 m line.
    assert 7.0 < result.path_length < 7.6
    assert result.path_length == pytest.approx(path_length(result.path))


def test_truncation_at_step_length(empty_two_rooms: Scene) -> None:
    nav = NavGrid.from_scene(empty_two_rooms)
    result = nav.move(Pose2D(1.0, 2.0, 2.0), (4.0, 2.0), 0.0, max_step_m=1.25)
    assert not result.reached and not result.blocked
    assert result.path_length == pytest.approx(1.25)
    assert (result.pose.x, result.pose.y) == pytest.approx((2.25, 2.0))
    assert result.pose.yaw == pytest.approx(0.0)  # facing along the path
    again = nav.move(result.pose, (4.0, 2.0), 0.5, max_step_m=3.0)
    assert again.reached and again.path_length == pytest.approx(1.75)
    assert again.pose.yaw == 0.5


def test_walk_into_wall_is_stopped(empty_two_rooms: Scene) -> None:
    nav = NavGrid.from_scene(empty_two_rooms)
    result = nav.move(Pose2D(3.0, 3.0, 0.0), (5.0, 3.0), 0.0, max_step_m=10.0)
    assert result.blocked and result.reached
    assert nav.is_free(*result.target)
    assert result.pose.x < 4.8  # stopped on this side of the wall
    assert math.dist(result.target, (5.0, 3.0)) < 0.4
    _assert_path_free(nav, result.path)
    outside = nav.move(Pose2D(3.0, 3.0, 0.0), (20.0, 3.0), 0.0, max_step_m=50.0)
    assert outside.blocked and nav.is_free(outside.pose.x, outside.pose.y)


def test_goal_inside_furniture_goes_to_nearest_free_cell() -> None:
    scene = two_rooms((box(1, "sofa", (2.5, 2.0, 0.4), (1.0, 1.0, 0.8), "left"),))
    nav = NavGrid.from_scene(scene)
    assert not nav.is_free(2.5, 2.0)
    result = nav.move(Pose2D(1.0, 1.0, 0.0), (2.5, 2.0), 0.0, max_step_m=10.0)
    assert result.blocked and result.reached
    assert nav.is_free(*result.target)
    assert 0.7 < math.dist(result.target, (2.5, 2.0)) < 0.9  # half size + radius + a cell
    _assert_path_free(nav, result.path)


def test_flat_objects_do_not_block() -> None:
    scene = two_rooms((box(1, "bath mat", (2.5, 2.0, 0.005), (1.0, 1.0, 0.01), "left"),))
    assert NavGrid.from_scene(scene).is_free(2.5, 2.0)


def test_paths_in_generated_scene_never_cross_blocked_cells() -> None:
    scene = generate_scene(4, "medium")
    nav = NavGrid.from_scene(scene)
    rng = np.random.default_rng(0)
    poses = nav.sample_free_poses(rng, 8)
    for start, goal in itertools.pairwise(poses):
        result = nav.move(start, goal.position(), goal.yaw, max_step_m=3.0)
        assert not result.blocked
        assert result.path_length <= 3.0 + 1e-9
        _assert_path_free(nav, result.path)
        assert nav.is_free(result.pose.x, result.pose.y)


def test_sample_free_poses_is_deterministic_and_separated(empty_two_rooms: Scene) -> None:
    nav = NavGrid.from_scene(empty_two_rooms)
    first = nav.sample_free_poses(np.random.default_rng(3), 5, min_separation_m=1.0)
    assert first == nav.sample_free_poses(np.random.default_rng(3), 5, min_separation_m=1.0)
    for i, a in enumerate(first):
        assert nav.is_free(a.x, a.y)
        assert all(math.hypot(a.x - b.x, a.y - b.y) >= 1.0 for b in first[i + 1 :])
