from __future__ import annotations

from typing import Any, cast

import numpy as np
import pytest

from agents.agent import AgentBrain
from agents.exploration import Explorer
from agents.mapping.discs import disc_mask
from agents.mapping.selection import FrontierRule
from agents.methods import METHODS
from agents.process import agent_streams
from agents.seeds import Streams
from commcp_runtime.config import AgentConfig, RunConfig
from commcp_runtime.errors import CommCPError
from commcp_runtime.geometry import Pose2D

from .helpers import episode, patchy_map


def test_no_frontier_means_turning_then_stopping_never_stalling() -> None:
    spec = episode()
    ex = Explorer(spec.bounds, Pose2D(1.0, 1.0, 0.0), spec.camera, Streams("tiny", 0, "r0"), use_tsdf=False)
    pose = Pose2D(1.0, 1.0, 0.0)
    kinds = []
    for step in range(5):
        d = ex.decide(pose, step, ["q0"], use_values=True)
        kinds.append(d.kind)
        pose = Pose2D(pose.x, pose.y, d.yaw)
        assert d.reason
    assert kinds == ["turn", "turn", "turn", "exhausted", "exhausted"]


def goals(rule: FrontierRule, seed: int, steps: int = 4) -> tuple[tuple[float, float], ...]:
    """The goals an explorer picks on a fixed partly seen map (dozens of frontiers), without
    a value map, as MMFBE runs."""
    ex = seen_map_explorer(rule, Streams("tiny", seed, "r0"))
    out = []
    for step in range(steps):
        d = ex.decide(Pose2D(5.0, 5.0, 0.0), step, ["q0"], use_values=False)
        assert d.kind == "frontier" and len(ex.frontiers) > 10
        out.append(d.goal)
    return tuple(out)


def seen_map_explorer(rule: FrontierRule, streams: Streams) -> Explorer:
    """An explorer on a fixed partly seen map (dozens of frontiers: helpers.patchy_map)."""
    spec = episode()
    ex = Explorer(spec.bounds, Pose2D(5.0, 5.0, 0.0), spec.camera, streams, frontier_rule=rule)
    patchy_map(ex)
    return ex


def test_best_rule_explorer_picks_the_same_frontiers_for_every_seed() -> None:
    assert len({goals("best", seed) for seed in range(6)}) == 1


def test_sampling_explorer_depends_on_the_seed() -> None:
    assert len({goals("sample", seed) for seed in range(6)}) > 1


def test_a_steps_frontier_draw_does_not_depend_on_earlier_draws() -> None:
    """Common random numbers: the draw at step k comes from (scene, seed, robot, k), not from
    one stream consumed at a rate that depends on the method's earlier steps."""
    streams = Streams("tiny", 3, "r0")
    walked = seen_map_explorer("sample", streams)
    for step in range(2):
        walked.decide(Pose2D(5.0, 5.0, 0.0), step, ["q0"], use_values=False)
    fresh = seen_map_explorer("sample", streams)
    at = [ex.decide(Pose2D(5.0, 5.0, 0.0), 2, ["q0"], use_values=False) for ex in (walked, fresh)]
    assert not walked._given_up
    assert at[0].goal == at[1].goal
    assert at[0].choice is not None and at[1].choice is not None
    assert np.array_equal(at[0].choice.probabilities, at[1].choice.probabilities)


def test_two_methods_on_the_same_scene_and_seed_draw_the_same_frontier_numbers() -> None:
    """The agent's streams are keyed by (scene, seed, robot), not by the method: brains of two
    methods in the same map state at the same step draw the same frontier."""
    spec = episode()
    cfgs = [RunConfig(seed=5, agent=AgentConfig(method=name)) for name in ("commcp", "no-cp", "com-control", "mmeuc")]
    streams = [agent_streams(spec, cfg, "r0") for cfg in cfgs]
    assert len(set(streams)) == 1
    assert agent_streams(spec, RunConfig(seed=6), "r0") != streams[0]
    decisions = []
    for cfg, s in zip(cfgs, streams, strict=True):
        brain = AgentBrain("r0", spec, cfg.agent, METHODS[cfg.agent.method], cast(Any, None), None, None, s, False)
        ex = brain.explorer
        seen = disc_mask(ex.spec, 4.0, 5.0, 3.0) | disc_mask(ex.spec, 6.5, 5.0, 2.0)
        ex.grids.floor_seen |= seen
        ex.grids.explored |= seen
        decisions.append(ex.decide(Pose2D(5.0, 5.0, 0.0), 4, ["q0"], use_values=True))
    assert len({d.goal for d in decisions}) == 1
    assert len({goals("sample", seed)[0] for seed in range(6)}) > 1  # the numbers do depend on the seed


def message_flags(com_value: float, steps: range) -> list[tuple[bool, bool]]:
    """(with_messages, changed) per step, on a map with own values and one message."""
    flags = []
    for step in steps:
        ex = seen_map_explorer("sample", Streams("tiny", 0, "r0"))
        ex.values.write_own("q0", (3.0, 5.0), 1.0)
        ex.values.write_own("q0", (7.5, 5.0), 0.5)
        ex.values.write_com("q0", (1.2, 5.0), com_value)
        d = ex.decide(Pose2D(5.0, 5.0, 0.0), step, ["q0"], use_values=True)
        flags.append((d.with_messages, d.changed))
    return flags


def test_the_decision_says_whether_messages_changed_the_frontier() -> None:
    """The same draw on the map without the message: a strong message changes the chosen
    frontier, a negligible one does not; without any message no choice counts."""
    plain = seen_map_explorer("sample", Streams("tiny", 0, "r0"))
    d = plain.decide(Pose2D(5.0, 5.0, 0.0), 4, ["q0"], use_values=True)
    assert (d.with_messages, d.changed) == (False, False)
    strong, faint = message_flags(3.0, range(2, 8)), message_flags(1e-9, range(2, 8))
    assert all(w for w, _ in strong + faint)
    assert any(c for _, c in strong)
    assert not any(c for _, c in faint)


def test_explorer_refuses_an_unknown_rule() -> None:
    spec = episode()
    with pytest.raises(CommCPError, match="frontier rule"):
        Explorer(
            spec.bounds, Pose2D(1.0, 1.0, 0.0), spec.camera, Streams("tiny", 0, "r0"), frontier_rule=cast(Any, "greedy")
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
            "r0", spec, AgentConfig(), m, cast(Any, None), None, None, Streams("tiny", 0, "r0"), use_tsdf=False
        )
        assert brain.explorer.frontier_rule == m.frontier_rule, m.name


def test_fixed_rule_gives_up_a_frontier_it_cannot_clear() -> None:
    """Standing still while the same frontier stays best: after ``give_up_steps`` steps the
    explorer moves on, and picks no frontier within ``give_up_radius_m`` of it while the map
    near it stays as it was (here: it never changes)."""
    spec = episode()
    ex = Explorer(spec.bounds, Pose2D(5.0, 5.0, 0.0), spec.camera, Streams("tiny", 0, "r0"), frontier_rule="best")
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
    ex = Explorer(spec.bounds, Pose2D(5.0, 5.0, 0.0), spec.camera, Streams("tiny", 0, "r0"), frontier_rule="best")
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
    ex = Explorer(spec.bounds, Pose2D(5.0, 5.0, 0.0), spec.camera, Streams("tiny", 0, "r0"), frontier_rule="sample")
    ex.grids.floor_seen |= disc_mask(ex.spec, 5.0, 5.0, 3.0)
    ex.grids.explored[:] = True
    ex.grids.explored &= ~disc_mask(ex.spec, 7.0, 5.0, 0.3)  # the patch, inside the seen disc
    kinds = [ex.decide(Pose2D(5.0, 5.0, 0.0), step, ["q0"], use_values=False).kind for step in range(12)]
    assert kinds[0] == "frontier"
    assert "turn" in kinds, kinds
    assert "frontier" not in kinds[kinds.index("turn") :], kinds
    assert ex._given_up
