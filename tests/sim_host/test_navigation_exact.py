"""The bounded planner (static components, Dijkstra stopped at the target's distance, lazy
shortening) against the whole-grid planner it replaced (``reference_navigation``): every
move, path and reachable set bit for bit, over thousands of random moves on procedural
scenes, a hand-built scene, a grid with islands and the mesh test scene."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from scipy.sparse.csgraph import dijkstra

from commcp_runtime.config import load_config
from commcp_runtime.geometry import Pose2D
from commcp_runtime.grid import GridSpec
from sim_host.loading import load_world
from sim_host.navigation import NavGrid
from sim_host.world import generate_scene
from tests.sim_host import reference_navigation as ref
from tests.sim_host.conftest import box, two_rooms

from . import hm3d_scene as hs

STEPS = (0.3, 1.0, 3.0, 3.0, 1000.0)


def _islands() -> NavGrid:
    """A grid of several free regions (so most goals lie in another component), with
    single free cells and diagonal-only contacts (no corner cutting: not connected)."""
    rng = np.random.default_rng(11)
    free = rng.random((60, 80)) < 0.62
    free[::15, :] = False
    free[:, ::20] = False
    return NavGrid(GridSpec(-1.0, -2.0, 0.1, 80, 60), free)


def _mesh_nav(tmp_path: Path) -> NavGrid:
    scene_dir = hs.write_scene_dir(tmp_path / "hm3d")
    cfg = load_config(None, ["scene.source=mesh", f"scene.path={scene_dir}", "robots.count=2"])
    nav = load_world(cfg).model.nav
    assert isinstance(nav, NavGrid)
    return nav


@pytest.fixture(scope="module")
def grids(tmp_path_factory: pytest.TempPathFactory) -> list[tuple[str, NavGrid]]:
    return _grids(tmp_path_factory.mktemp("grids"))


def _grids(tmp_path: Path) -> list[tuple[str, NavGrid]]:
    grids = [
        (f"{size} {seed}", NavGrid.from_scene(generate_scene(seed, size)))
        for seed, size in ((0, "small"), (1, "medium"), (2, "large"), (3, "medium"))
    ]
    sofa = box(1, "sofa", (2.5, 2.0, 0.4), (1.0, 1.0, 0.8), "left")
    grids += [("two rooms", NavGrid.from_scene(two_rooms((sofa,)))), ("islands", _islands())]
    return [*grids, ("mesh", _mesh_nav(tmp_path))]


def _random_point(nav: NavGrid, rng: np.random.Generator) -> tuple[float, float]:
    """Anywhere on the grid and a little beyond it: free, blocked and outside cells."""
    spec = nav.spec
    x = rng.uniform(spec.x0 - 0.5, spec.x0 + spec.nx * spec.cell + 0.5)
    y = rng.uniform(spec.y0 - 0.5, spec.y0 + spec.ny * spec.cell + 0.5)
    return float(x), float(y)


def _start(nav: NavGrid, rng: np.random.Generator) -> Pose2D:
    """Mostly a free cell's centre or a point inside a free cell; sometimes anywhere."""
    yaw = float(rng.uniform(-math.pi, math.pi))
    if rng.random() < 0.2:
        return Pose2D(*_random_point(nav, rng), yaw)
    rows, cols = np.nonzero(nav.free)
    i = int(rng.integers(len(rows)))
    x, y = nav.spec.centre_rc(int(rows[i]), int(cols[i]))
    if rng.random() < 0.5:
        x, y = x + float(rng.uniform(-0.049, 0.049)), y + float(rng.uniform(-0.049, 0.049))
    return Pose2D(x, y, yaw)


def _same(new: object, old: object) -> bool:
    return repr(new) == repr(old)  # float reprs round-trip: equal reprs are equal bits (and -0.0 != 0.0)


def _check_moves(grids: list[tuple[str, NavGrid]], per_grid: int, chains: int) -> int:
    """``per_grid`` single moves per grid, and ``chains`` chains of moves towards one goal
    until it is reached (each step from where the last ended, as robots move), bit for bit
    against the whole-grid planner; returns how many moves were compared."""
    moves = 0
    for seed, (name, nav) in enumerate(grids):
        rng = np.random.default_rng(seed)
        for _ in range(per_grid):
            start, goal = _start(nav, rng), _random_point(nav, rng)
            step, yaw = float(rng.choice(STEPS)), float(rng.uniform(-3.0, 3.0))
            new, old = nav.move(start, goal, yaw, step), ref.move(nav, start, goal, yaw, step)
            assert _same(new, old), (name, start, goal, step)
            moves += 1
        for _ in range(chains):
            pose, goal = _start(nav, rng), _random_point(nav, rng)
            for _ in range(40):
                new, old = nav.move(pose, goal, 0.5, 1.5), ref.move(nav, pose, goal, 0.5, 1.5)
                assert _same(new, old), (name, pose, goal)
                moves += 1
                if new.reached:
                    break
                pose = new.pose
    return moves


def test_moves_equal_the_whole_grid_planner(grids: list[tuple[str, NavGrid]]) -> None:
    assert _check_moves(grids, per_grid=110, chains=4) > 800


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_many_more_moves_equal_the_whole_grid_planner(grids: list[tuple[str, NavGrid]]) -> None:
    assert _check_moves(grids, per_grid=700, chains=30) > 5500


def test_paths_and_reachable_sets_equal_the_whole_grid_planner(grids: list[tuple[str, NavGrid]]) -> None:
    for seed, (name, nav) in enumerate(grids):
        rng = np.random.default_rng(100 + seed)
        for _ in range(40):
            start, goal = _start(nav, rng).position(), _random_point(nav, rng)
            assert _same(nav._grid_path(start, goal), ref.grid_path(nav, start, goal)), (name, start, goal)
            assert _same(nav.shortest_path(start, goal), ref.shortest_path(nav, start, goal)), (name, start, goal)
            reach = nav.reachable_from(*start)
            assert reach.dtype == np.bool_ and np.array_equal(reach, ref.reachable_from(nav, *start)), name


def test_limited_dijkstra_settles_like_the_full_one() -> None:
    """What the planner rests on: scipy's Dijkstra stopped at a target's distance gives
    the same distances and predecessors, ties included, for every cell it settles."""
    nav = NavGrid.from_scene(generate_scene(5, "large"))
    rng = np.random.default_rng(5)
    free = np.flatnonzero(nav.free.ravel())
    for _ in range(200):
        source, target = (int(i) for i in rng.choice(free, 2))
        dist, pred = dijkstra(nav._graph, indices=source, return_predecessors=True)
        if not math.isfinite(dist[target]):
            continue
        near, near_pred = dijkstra(nav._graph, indices=source, return_predecessors=True, limit=dist[target])
        settled = np.isfinite(near)
        assert np.array_equal(settled, dist <= dist[target])
        assert np.array_equal(near[settled], dist[settled]) and np.array_equal(near_pred[settled], pred[settled])


def test_no_free_cell() -> None:
    nav = NavGrid(GridSpec(0.0, 0.0, 0.1, 5, 4), np.zeros((4, 5), dtype=bool))
    assert nav.shortest_path((0.2, 0.2), (0.3, 0.1)) is None
    start = Pose2D(0.2, 0.2, 1.0)
    assert _same(nav.move(start, (0.3, 0.1), 0.0, 1.0), ref.move(nav, start, (0.3, 0.1), 0.0, 1.0))
    with pytest.raises(ValueError, match="no free cell"):
        nav.reachable_from(0.2, 0.2)
