"""Issue 18: the incremental mapping step is bit-identical to the reference (pre-rewrite)
step: grids, navigable cells, island, frontiers (cells, points, normals, sizes,
viewpoints, order), value maps, selection probabilities, choices and the generator state.

Equality is exact (``np.array_equal``, ``==`` on floats) everywhere.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import ndimage

from agents.mapping.floor_maps import binary_closing
from agents.mapping.frontiers import FrontierParams, cluster_cells, detect_frontiers, frontier_mask
from agents.mapping.values import ValueMaps
from bench.bench_mapping import serpentine
from commcp_runtime.geometry import Pose2D
from commcp_runtime.grid import GridSpec
from tests.agents.mapping.boxworld import room_grid_scene, two_room_scene
from tests.agents.mapping.equivalence import run_both
from tests.agents.mapping.reference import frontiers as ref_frontiers
from tests.agents.mapping.reference import values as ref_values


def random_walk(bounds: tuple[float, float, float, float], steps: int, seed: int) -> list[Pose2D]:
    """A seeded walk with turns of up to 90°, kept inside ``bounds`` (shrunk by 0.4 m)."""
    rng = np.random.default_rng(seed)
    x0, y0, x1, y1 = bounds
    x, y, yaw = (x0 + x1) / 2, (y0 + y1) / 2, 0.0
    poses = []
    for _ in range(steps):
        poses.append(Pose2D(x, y, yaw))
        yaw = float(yaw + rng.uniform(-math.pi / 2, math.pi / 2))
        x = float(np.clip(x + 0.8 * math.cos(yaw), x0 + 0.4, x1 - 0.4))
        y = float(np.clip(y + 0.8 * math.sin(yaw), y0 + 0.4, y1 - 0.4))
    return poses


def test_serpentine_through_six_rooms_is_identical() -> None:
    assert run_both(room_grid_scene(3, 2), serpentine(3, 2, 30), 320, 240) > 100


def test_full_resolution_frames_are_identical() -> None:
    assert run_both(room_grid_scene(4, 3), serpentine(4, 3, 10), 640, 480) > 50


def test_two_rooms_spinning_and_walking_is_identical() -> None:
    spin = [Pose2D(2.5, 2.0, float(a)) for a in np.linspace(0.0, 2 * np.pi, 8, endpoint=False)]
    walk = [Pose2D(2.5 + 0.5 * i, 2.0 + 0.2 * math.sin(i), 0.3 * i) for i in range(12)]
    assert run_both(two_room_scene(), spin + walk, 320, 240, seed=3) > 20


@pytest.mark.parametrize("seed", [1, 2])
def test_random_walks_without_furniture_are_identical(seed: int) -> None:
    scene = room_grid_scene(2, 2, furniture=False)
    assert run_both(scene, random_walk(scene.bounds, 25, seed), 320, 240, seed=seed) > 20


def test_closing_matches_scipy_on_random_masks_borders_included() -> None:
    rng = np.random.default_rng(0)
    for _ in range(200):
        mask = rng.random(tuple(rng.integers(1, 30, 2))) < rng.random()
        for r in (1, 2, 3):
            yy, xx = np.mgrid[-r : r + 1, -r : r + 1]
            assert np.array_equal(
                binary_closing(mask, r), ndimage.binary_closing(mask, structure=xx**2 + yy**2 <= r**2)
            )


def test_frontier_mask_and_clusters_match_on_random_maps() -> None:
    rng = np.random.default_rng(1)
    spec = GridSpec.from_bounds(0.0, 0.0, 4.0, 3.0)
    for trial in range(150):
        unexplored = rng.random(spec.shape_xy) < rng.uniform(0.05, 0.6)
        explored = ~unexplored & (rng.random(spec.shape_xy) < 0.9)
        island = rng.random(spec.shape_xy) < 0.95
        cluster_when = int(rng.choice([0, 10, 10_000]))
        p = FrontierParams(cluster_when_more_than=cluster_when)
        ref_p = ref_frontiers.FrontierParams(cluster_when_more_than=cluster_when)
        mask = frontier_mask(island, explored, unexplored, p)
        assert np.array_equal(mask, ref_frontiers.frontier_mask(island, explored, unexplored, ref_p)), trial
        ref_clusters = ref_frontiers.cluster_cells(mask, ref_p)
        clusters = cluster_cells(mask, p)
        assert len(clusters) == len(ref_clusters) and all(map(np.array_equal, clusters, ref_clusters)), trial
        robot = (float(rng.uniform(0, 4)), float(rng.uniform(0, 3)))
        ref = [
            tuple(vars(f).values())
            for f in ref_frontiers.detect_frontiers(spec, island, explored, unexplored, robot, ref_p)
        ]
        assert [tuple(vars(f).values()) for f in detect_frontiers(spec, island, explored, unexplored, robot, p)] == ref


def test_zero_normal_sums_fall_back_to_the_robot_direction_identically() -> None:
    """A frontier cell whose unexplored neighbours balance out (normal sum exactly 0)."""
    spec = GridSpec.from_bounds(0.0, 0.0, 2.0, 2.0)
    unexplored = spec.zeros_xy(np.bool_)
    unexplored[[9, 9, 11, 11], [8, 10, 8, 10]] = True  # the four diagonal neighbours of (10, 9): sum 0
    explored = ~unexplored
    island = np.ones(spec.shape_xy, dtype=bool)
    for robot in ((0.3, 0.4), (1.05, 1.05)):  # the second sits on the frontier: no direction
        new = detect_frontiers(spec, island, explored, unexplored, robot)
        ref = ref_frontiers.detect_frontiers(spec, island, explored, unexplored, robot)
        assert [tuple(vars(f).values()) for f in new] == [tuple(vars(f).values()) for f in ref]
        assert any(f.cell == (10, 9) for f in new)


@pytest.mark.parametrize("sigma", [5.0, 0.0, 2.5])
def test_incremental_value_maps_match_full_recomputation(sigma: float) -> None:
    rng = np.random.default_rng(int(sigma * 10))
    spec = GridSpec.from_bounds(0.0, 0.0, 12.0, 7.0)
    new, ref = ValueMaps(spec, sigma), ref_values.ValueMaps(spec, sigma)
    asked = [("a",), ("a", "b"), ("b", "a"), ("c", "a", "b"), ("a", "a"), ("x",), ("b",)]
    for step in range(120):
        for _ in range(int(rng.integers(0, 4))):
            q = str(rng.choice(["a", "b", "c"]))
            xy = (float(rng.uniform(-1.0, 13.0)), float(rng.uniform(-1.0, 8.0)))
            value, radius = float(rng.normal()), float(rng.choice([1.0, 0.5, 3.0]))
            com = bool(rng.random() < 0.3)
            for maps in (new, ref):
                (maps.write_com if com else maps.write_own)(q, xy, value, radius)
        ids = asked[int(rng.integers(0, len(asked)))]
        assert np.array_equal(new.final(ids), ref.final(ids)), (step, ids)
    # Many writes between two reads of a cached map: recomputed whole, still identical.
    for i in range(60):
        for maps in (new, ref):
            maps.write_own("a", (0.2 * i, 3.0), 0.01 * i)
    assert np.array_equal(new.final(("a", "b")), ref.final(("a", "b")))
    final = new.final(("a",))
    final[:] = 7.0  # a caller's copy: the cache is not touched
    assert np.array_equal(new.final(("a",)), ref.final(("a",)))
    new.sigma_cells = ref.sigma_cells = sigma + 1.0  # a changed smoothing is not served stale
    assert np.array_equal(new.final(("a",)), ref.final(("a",)))
