"""An Explorer driven by the sim's renderer and navigation (no bus) explores until the
house is seen: it gives up only when less than 5 % of its reachable floor is unseen."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest

from agents.exploration import Explorer
from agents.mapping.discs import disc_mask
from agents.mapping.floor_maps import GridParams, explored_band
from agents.mapping.frontiers import FrontierParams
from agents.mapping.selection import FrontierRule
from agents.seeds import Streams
from commcp_runtime.geometry import Pose2D
from commcp_runtime.schema import CameraSpec
from sim_host.coverage import FloorCoverage
from sim_host.episode import action_duration
from sim_host.render import Camera
from sim_host.sources import WorldModel, box_world
from sim_host.world.generate import generate_scene
from tests.agents.helpers import patchy_map
from tests.sim_host.conftest import two_rooms

CAMERA = Camera(160, 120, 120.0)
SPEC = CameraSpec(width=160, height=120, hfov_deg=120.0, height_m=1.5, tilt_deg=-30.0, max_depth_m=10.0)


@dataclass(frozen=True)
class Stop:
    kind: str
    time: float
    coverage: float


def explore(world: WorldModel, start: Pose2D, rule: FrontierRule, t_max: float) -> Stop:
    """Sense, map, decide and move (1 m/s, 3 m steps) until the explorer is exhausted or
    ``t_max`` has passed, as the sim host and an agent would, without the bus."""
    ex = Explorer(world.scene.bounds, start, SPEC, Streams("cov", 3, "r0"), frontier_rule=rule)
    coverage = FloorCoverage(world.nav, CAMERA, {"r0": start})
    pose, t, step, kind = start, 0.0, 0, "frontier"
    while t < t_max:
        depth = np.ascontiguousarray(world.renderer.render(pose, CAMERA).depth)
        coverage.observe("r0", pose, depth)
        ex.grids.integrate(depth, ex.k, ex.c2w(pose))
        decision = ex.decide(pose, step, ["q0"], use_values=False)
        kind = decision.kind
        if kind == "exhausted":
            break
        moved = world.nav.move(pose, decision.goal, decision.yaw, 3.0)
        t += action_duration(pose, moved.pose, moved.path_length, 1.0)
        pose, step = moved.pose, step + 1
    return Stop(kind, t, coverage.robot("r0"))


@pytest.mark.parametrize("rule", ["best", "sample"])
def test_the_explorer_sees_both_rooms_before_it_gives_up(rule: FrontierRule) -> None:
    stop = explore(box_world("test", two_rooms()), Pose2D(1.5, 2.0, 0.0), rule, t_max=600.0)
    assert stop.kind == "exhausted"  # it does stop, well before the budget
    assert stop.coverage > 0.95, f"gave up at {stop.time:.0f} s with {stop.coverage:.0%} seen"


@pytest.mark.slow
def test_the_explorer_sees_a_procedural_house_before_it_gives_up() -> None:
    world = box_world("procedural", generate_scene(0, size_class="small"))
    start = Pose2D(1.75, 2.15, -2.77)  # where robot r2 of `commcp up --robots 3` starts
    stop = explore(world, start, "best", t_max=826.0)
    assert stop.kind == "exhausted" and stop.coverage > 0.95, stop


def test_a_frontiers_viewpoint_lies_inside_the_floor_band_the_camera_explores() -> None:
    near, far = explored_band(GridParams(), 320, 240, 120.0, 1.5, -30.0)
    assert 0.15 < near < 0.25 and 1.45 < far < 1.55  # the default camera
    ex = Explorer((0.0, 0.0, 10.0, 10.0), Pose2D(5.0, 5.0, 0.0), SPEC, Streams("cov", 0, "r0"))
    assert near < ex.frontier_params.backoff_m < far
    assert ex.frontier_params.backoff_m < FrontierParams.backoff_m  # EUC's 1.5 m is the band's edge


def test_a_given_up_frontier_comes_back_once_the_map_near_it_changes() -> None:
    ex = Explorer((0.0, 0.0, 10.0, 10.0), Pose2D(5.0, 5.0, 0.0), SPEC, Streams("cov", 0, "r0"), frontier_rule="best")
    patchy_map(ex)
    pose = Pose2D(5.0, 5.0, 0.0)
    first = ex.decide(pose, 0, ["q0"], use_values=False)
    for step in range(1, Explorer.give_up_steps):  # standing still at the same frontier
        assert ex.decide(pose, step, ["q0"], use_values=False).goal == first.goal
    after = ex.decide(pose, 9, ["q0"], use_values=False)
    assert after.kind == "frontier" and after.goal != first.goal  # suspended
    assert first.choice is not None
    fx, fy = first.choice.frontier.xy
    ex.grids.explored |= disc_mask(ex.spec, fx + 0.3 * math.copysign(1, fx - 5.0), fy, 0.3)  # seen from elsewhere
    ex.frontiers = []
    ex.decide(pose, 10, ["q0"], use_values=False)
    assert not ex._given_up  # reopened
