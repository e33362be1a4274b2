"""The sim's episode without a bus: SimWorld.step, driven directly (no Zenoh session)."""

from __future__ import annotations

import asyncio
from typing import Any

import numpy as np
import pytest

from commcp_runtime.config import load_config
from commcp_runtime.schema import Action, AnswerRecord, EpisodeResult, Observation
from sim_host.loading import load_world
from sim_host.sim_world import SimWorld
from tests.fakes import messages

RUN = "world"


def world(robots: int = 2) -> SimWorld:
    cfg = load_config(overrides=[f"--run={RUN}", f"--robots.count={robots}", "--scene.seed=5", "--rerun.mode=off"])
    return SimWorld(cfg, load_world(cfg))


def act(rid: str, seq: int, kind: str, goal: tuple[float, float] = (0.0, 0.0), **fields: Any) -> Action:
    return messages.step(seq, kind, rid, run=RUN, goal=goal, **fields)


async def walk(sim: SimWorld) -> list[Observation]:
    """Each robot observes, walks 3 m east, and stops answering its first question."""
    results: list[EpisodeResult] = []
    sim.on_result = results.append

    async def robot(rid: str) -> list[Observation]:
        seen = [await sim.step(rid, act(rid, 0, "observe"))]
        x, y, _ = seen[0].pose
        seen.append(await sim.step(rid, act(rid, 1, "move", (x + 3.0, y))))
        q = next(q for q in sim.spec.questions if q.owner == rid)
        answer = AnswerRecord(qid=q.qid, letter="B", answered_by=rid, confidence=0.8)
        seen.append(await sim.step(rid, act(rid, 2, "stop", answers=(answer,))))
        return seen

    seen = await asyncio.wait_for(asyncio.gather(robot("r0"), robot("r1")), 60)
    assert len(results) == 1 and sim.result is results[0]
    return [o for per_robot in seen for o in per_robot]


def test_a_world_steps_robots_to_a_result_without_a_bus() -> None:
    sim = world()
    seen = asyncio.run(walk(sim))
    first, moved, last = seen[:3]
    assert first.sim_time == 0.0 and first.rgb.shape == (240, 320, 3)
    assert moved.sim_time > 0.0 and moved.path_length > 0.0 and last.done and last.reason == "stopped"
    assert sim.result is not None and {r.rid for r in sim.result.robots} == {"r0", "r1"}
    answered = {q.qid: q.letter for q in sim.result.questions if q.letter}
    assert len(answered) == 2 and set(answered.values()) == {"B"}


def test_the_same_actions_give_the_same_observations() -> None:
    one, two = asyncio.run(walk(world())), asyncio.run(walk(world()))
    assert [(o.robot, o.pose, o.sim_time) for o in one] == [(o.robot, o.pose, o.sim_time) for o in two]
    assert all(np.array_equal(a.depth, b.depth) for a, b in zip(one, two, strict=True))


def test_a_stopped_robot_is_told_so_and_the_images_are_left_out_when_not_asked() -> None:
    async def scenario() -> None:
        sim = world(robots=1)
        bare = await sim.step("r0", act("r0", 0, "observe", images=False))
        assert bare.rgb.size == 0 and bare.depth.size > 0
        await sim.step("r0", act("r0", 1, "stop"))
        again = await sim.step("r0", act("r0", 2, "observe"))
        assert again.done and again.reason == "robot already stopped"

    asyncio.run(scenario())


@pytest.mark.parametrize("gap", [True, False])
def test_a_gap_in_the_record_is_reported(gap: bool) -> None:
    async def scenario() -> list[tuple[str, int]]:
        sim = world(robots=1)
        gaps: list[tuple[str, int]] = []
        sim.on_gap = lambda rid, seq: gaps.append((rid, seq))
        await sim.step("r0", act("r0", 0, "observe", sent=(0,) if gap else ()))
        return gaps

    assert asyncio.run(scenario()) == ([("r0", 0)] if gap else [])
