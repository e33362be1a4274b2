from __future__ import annotations

from typing import Any, cast

import numpy as np
import pytest

from agents.agent import AgentBrain
from agents.exploration import Explorer
from agents.mapping.grid import disc_mask
from agents.mapping.selection import FrontierRule
from agents.methods import METHODS
from commcp_runtime.config import AgentConfig
from commcp_runtime.errors import CommCPError
from commcp_runtime.geometry import Pose2D

from .helpers import episode, patchy_map


def test_no_frontier_means_turning_then_stopping_never_stalling() -> None:
    spec = episode()
    ex = Explorer(spec.bounds, Pose2D(1.0, 1.0, 0.0), spec.camera, np.random.default_rng(0), use_tsdf=False)
    pose = Pose2D(1.0, 1.0, 0.0)
    kinds = []
    for step in range(5):
        d = ex.decide(pose, step, ["q0"], use_values=True)
        kinds.append(d.kind)
        pose = Pose2D(pose.x, pose.y, d.yaw)
        assert d.reason
    assert kinds == ["turn", "turn", "turn", "exhausted", "exhausted"]


def goals(rule: FrontierRule, seed: int, steps: int = 4) -> tuple[tuple[float, float], ...]:
    """The goals an explorer picks on a fixed partly seen map (two overlapping seen discs,
    dozens of frontiers around them), without a value map, as MMFBE runs."""
    spec = episode()
    rng = np.random.default_rng(seed)
    ex = Explorer(spec.bounds, Pose2D(5.0, 5.0, 0.0), spec.camera, rng, frontier_rule=rule)
    patchy_map(ex)
    before = rng.bit_generator.state
    out = []
    for step in range(steps):
        d = ex.decide(Pose2D(5.0, 5.0, 0.0), step, ["q0"], use_values=False)
        assert d.kind == "frontier" and len(ex.frontiers) > 10
        out.append(d.goal)
    assert (rng.bit_generator.state == before) == (rule == "best")  # only sampling draws
    return tuple(out)


def test_best_rule_explorer_picks_the_same_frontiers_for_every_seed() -> None:
    assert len({goals("best", seed) for seed in range(6)}) == 1


def test_sampling_explorer_depends_on_the_seed() -> None:
    assert len({goals("sample", seed) for seed in range(6)}) > 1


def test_explorer_refuses_an_unknown_rule() -> None:
    spec = episode()
    with pytest.raises(CommCPError, match="frontier rule"):
        Explorer(
            spec.bounds, Pose2D(1.0, 1.0, 0.0), spec.camera, np.random.default_rng(0), frontier_rule=cast(Any, "greedy")
        )


def test_only_mmfbe_uses_the_fixed_rule() -> None:
    assert {m.name: m.frontier_rule for m in METHODS.values()} == {
        "commcp": "sample",
        "no-cp": "sample",
        "com-control": "sample",
        "no-answer-sharing": "sample",
        "mmeuc": "sample",
        "mmfbe": "best",
    }


def test_agent_brain_explores_by_its_methods_rule() -> None:
    spec = episode()
    for m in METHODS.values():
        brain = AgentBrain(
            "r0", spec, AgentConfig(), m, cast(Any, None), None, None, np.random.default_rng(0), use_tsdf=False
        )
        assert brain.explorer.frontier_rule == m.frontier_rule, m.name


def test_fixed_rule_gives_up_a_frontier_it_cannot_clear() -> None:
    """Standing still while the same frontier stays best: after ``give_up_steps`` steps the
    explorer moves on, and picks no frontier within ``give_up_radius_m`` of it while the map
    near it stays as it was (here: it never changes)."""
    spec = episode()
    ex = Explorer(spec.bounds, Pose2D(5.0, 5.0, 0.0), spec.camera, np.random.default_rng(0), frontier_rule="best")
    seen = disc_mask(ex.spec, 4.0, 5.0, 3.0) | disc_mask(ex.spec, 6.5, 5.0, 2.0)
    ex.grids.floor_seen |= seen
    ex.grids.explored |= seen
    picked = [ex.decide(Pose2D(5.0, 5.0, 0.0), step, ["q0"], use_values=False).goal for step in range(8)]
    first = picked[0]
    assert picked[: Explorer.give_up_steps] == [first] * Explorer.give_up_steps
    later = picked[Explorer.give_up_steps]
    assert np.hypot(later[0] - first[0], later[1] - first[1]) > 0.1
    assert len(set(picked)) >= 8 // Explorer.give_up_steps


def test_fixed_rule_keeps_a_frontier_while_the_robot_moves_towards_it() -> None:
    spec = episode()
    ex = Explorer(spec.bounds, Pose2D(5.0, 5.0, 0.0), spec.camera, np.random.default_rng(0), frontier_rule="best")
    seen = disc_mask(ex.spec, 4.0, 5.0, 3.0) | disc_mask(ex.spec, 6.5, 5.0, 2.0)
    ex.grids.floor_seen |= seen
    ex.grids.explored |= seen
    for step in range(6):  # the robot advances 0.5 m a step: never "stuck"
        ex.decide(Pose2D(5.0 + 0.5 * step, 5.0, 0.0), step, ["q0"], use_values=False)
    assert not ex._given_up


def test_sampled_rule_gives_up_frontiers_it_cannot_clear() -> None:
    """One small unexplored patch (a few frontiers within 0.5 m of each other) that never
    clears while the robot stands still: the sampled rule, too, gives those frontiers up
    and turns to look around instead of standing there until the time budget runs out."""
    spec = episode()
    ex = Explorer(spec.bounds, Pose2D(5.0, 5.0, 0.0), spec.camera, np.random.default_rng(0), frontier_rule="sample")
    ex.grids.floor_seen |= disc_mask(ex.spec, 5.0, 5.0, 3.0)
    ex.grids.explored[:] = True
    ex.grids.explored &= ~disc_mask(ex.spec, 7.0, 5.0, 0.3)  # the patch, inside the seen disc
    kinds = [ex.decide(Pose2D(5.0, 5.0, 0.0), step, ["q0"], use_values=False).kind for step in range(12)]
    assert kinds[0] == "frontier"
    assert "turn" in kinds, kinds
    assert "frontier" not in kinds[kinds.index("turn") :], kinds
    assert ex._given_up
