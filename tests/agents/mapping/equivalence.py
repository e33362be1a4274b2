"""Run the reference (pre-issue-18) mapping step and the package's step side by side.

Both are fed the same depth frames and value writes; every per-step output the agent's
decisions depend on is collected so that a test can demand bit-identical results.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from agents.mapping.floor_maps import FloorGrids
from agents.mapping.frontiers import detect_frontiers
from agents.mapping.selection import MapView, select_frontier
from agents.mapping.values import ValueMaps
from commcp_runtime.geometry import Pose2D, camera_to_world, intrinsics
from commcp_runtime.grid import GridSpec
from tests.agents.mapping.boxworld import BoxScene
from tests.agents.mapping.reference import frontiers as ref_frontiers
from tests.agents.mapping.reference import grids as ref_grids
from tests.agents.mapping.reference import selection as ref_selection
from tests.agents.mapping.reference import values as ref_values

QUESTIONS = ("q0", "q1", "q2")

Frame = tuple[np.ndarray, np.ndarray, np.ndarray]  # depth, intrinsics, camera to world


@dataclass
class StepOutputs:
    """What one step of one implementation produced."""

    grids: dict[str, np.ndarray]
    frontiers: list[tuple[Any, ...]]
    finals: list[np.ndarray]
    choices: list[tuple[Any, ...]]
    rng_state: Any


class Pipeline:
    """One implementation's map state (``reference`` picks the pre-issue-18 code)."""

    def __init__(self, spec: GridSpec, start: tuple[float, float], seed: int, reference: bool) -> None:
        self.reference, self.spec = reference, spec
        self.grids: Any = (ref_grids.FloorGrids if reference else FloorGrids)(spec, start)
        self.values: Any = (ref_values.ValueMaps if reference else ValueMaps)(spec)
        self.rng = np.random.default_rng(seed)

    def step(self, depth: np.ndarray, k: np.ndarray, c2w: np.ndarray, pose: Pose2D, step: int) -> StepOutputs:
        g = self.grids
        g.integrate(depth, k, c2w)
        robot = pose.position()
        nav = g.navigable()
        island = g.island(robot)
        unexplored = g.unexplored()
        detect = ref_frontiers.detect_frontiers if self.reference else detect_frontiers
        frontiers = detect(self.spec, island, g.explored, unexplored, robot)
        grids = {
            "explored": g.explored.copy(),
            "floor_seen": g.floor_seen.copy(),
            "occupied": g.occupied.copy(),
            "free": g.free(),
            "unexplored": unexplored,
            "navigable": nav,
            "island": island,
        }
        self._write_values(pose, step)
        # Several orders and subsets of open questions, as the agent and its viewer ask.
        asked: list[tuple[str, ...]] = [QUESTIONS, ("q1", "q0"), (QUESTIONS[step % 3],)]
        finals = [self.values.final(ids) for ids in asked]
        choices = [self._choose(frontiers, unexplored, g.occupied, values, pose, step) for values in (None, finals[0])]
        return StepOutputs(
            grids, [dataclasses.astuple(f) for f in frontiers], finals, choices, self.rng.bit_generator.state
        )

    def _write_values(self, pose: Pose2D, step: int) -> None:
        """Stand-in VLM values: own values ahead and to the side, communicated values
        (negative ones too) every third step, a disc at the map edge now and then."""
        writes = np.random.default_rng(1000 + step)  # the same writes for both pipelines
        for i, q in enumerate(QUESTIONS[: 1 + step % 3]):
            d = 2.0 + 2.0 * i
            xy = (pose.x + d * math.cos(pose.yaw + 0.4 * i), pose.y + d * math.sin(pose.yaw + 0.4 * i))
            self.values.write_own(q, xy, float(writes.random()))
        if step % 3 == 0:
            self.values.write_com("q1", (pose.x - 1.0, pose.y), float(writes.normal()))
        if step % 7 == 3:
            self.values.write_own("q0", (self.spec.x0, self.spec.y0 + 0.3), float(writes.random()))

    def _choose(
        self,
        frontiers: list[Any],
        unexplored: np.ndarray,
        occupied: np.ndarray,
        values: np.ndarray | None,
        pose: Pose2D,
        step: int,
    ) -> tuple[Any, ...]:
        sel = ref_selection if self.reference else None
        out: list[Any] = []
        for rule in ("sample", "best"):
            view = (sel.MapView if sel else MapView)(self.spec, unexplored, occupied, values)
            pick = (sel.select_frontier if sel else select_frontier)(
                view, frontiers, pose.position(), pose.yaw, step, self.rng, rule=rule
            )
            out.append(None if pick is None else (pick.index, pick.viewpoint, pick.heading, pick.probabilities))
        return tuple(out)


def frames(scene: BoxScene, poses: list[Pose2D], width: int, height: int) -> Iterator[Frame]:
    """Depth frame, intrinsics and camera pose of each robot pose (EUC's camera)."""
    k = intrinsics(width, height, 120.0)
    for pose in poses:
        c2w = camera_to_world(pose, 1.5, -30.0)
        yield scene.render_depth(k, c2w, width, height), k, c2w


def assert_same(ref: StepOutputs, new: StepOutputs, where: str) -> None:
    """Exact equality of everything one step produced."""
    for name, grid in ref.grids.items():
        assert grid.dtype == new.grids[name].dtype and np.array_equal(grid, new.grids[name]), f"{where}: {name}"
    assert ref.frontiers == new.frontiers, f"{where}: frontiers"
    for a, b in zip(ref.finals, new.finals, strict=True):
        assert np.array_equal(a, b), f"{where}: value map"
    for ref_pair, new_pair in zip(ref.choices, new.choices, strict=True):
        for r, n in zip(ref_pair, new_pair, strict=True):
            assert (r is None) == (n is None), f"{where}: choice"
            if r is not None and n is not None:
                assert r[:3] == n[:3] and np.array_equal(r[3], n[3]), f"{where}: choice {r[:3]} vs {n[:3]}"
    assert ref.rng_state == new.rng_state, f"{where}: generator state"


def run_both(scene: BoxScene, poses: list[Pose2D], width: int, height: int, seed: int = 0) -> int:
    """Run both pipelines over ``poses``; assert each step identical; the frontiers seen."""
    spec = GridSpec.from_bounds(*scene.bounds, margin=0.5)
    ref = Pipeline(spec, poses[0].position(), seed, reference=True)
    new = Pipeline(spec, poses[0].position(), seed, reference=False)
    seen = 0
    for step, (frame, pose) in enumerate(zip(frames(scene, poses, width, height), poses, strict=True)):
        a, b = ref.step(*frame, pose, step), new.step(*frame, pose, step)
        assert_same(a, b, f"step {step} at ({pose.x:.2f}, {pose.y:.2f}, {pose.yaw:.2f})")
        seen += len(a.frontiers)
    return seen
