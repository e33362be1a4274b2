"""The sim host as an OS process, driven by a test client through the bus."""

from __future__ import annotations

import asyncio

import pytest

from commcp_runtime import keys
from commcp_runtime.bus import Bus, BusConfig
from commcp_runtime.geometry import Pose2D
from commcp_runtime.schema import AnswerRecord, EpisodeResult, EpisodeSpec, Observation
from sim_host.episode import action_duration
from tests.conftest import Children
from tests.fakes import messages

RUN = "simtest"


def action(
    seq: int,
    kind: str,
    goal: tuple[float, float] = (0.0, 0.0),
    yaw: float = 0.0,
    answers: tuple[AnswerRecord, ...] = (),
) -> bytes:
    return messages.action(seq, kind, "r0", run=RUN, goal=goal, yaw=yaw, answers=answers)


async def drive(endpoint: str) -> tuple[EpisodeSpec, list[Observation], EpisodeResult]:
    async with await Bus.open(BusConfig(connect=(endpoint,))) as bus:
        results = bus.subscribe(keys.results(RUN))
        await bus.wait_for_member(keys.alive_sim(RUN), timeout=60)
        spec = EpisodeSpec.from_bytes(await bus.query_one(keys.sim_episode(RUN), timeout=10))
        step_key = keys.sim_step(RUN, "r0")
        obs = [Observation.from_bytes(await bus.query_one(step_key, action(0, "observe"), timeout=30))]
        _, y, _ = obs[0].pose
        wall_x = spec.bounds[2] + 5.0  # far outside the house: the walk must stop at the wall
        obs.append(Observation.from_bytes(await bus.query_one(step_key, action(1, "move", (wall_x, y)), timeout=30)))
        # A retried step (same seq) gets the same observation, not a second move.
        again = Observation.from_bytes(await bus.query_one(step_key, action(1, "move", (wall_x, y)), timeout=30))
        assert again.pose == obs[1].pose and again.sim_time == obs[1].sim_time
        q = spec.questions[0]
        final = action(2, "stop", answers=(AnswerRecord(qid=q.qid, letter="A", answered_by="r0", confidence=0.9),))
        obs.append(Observation.from_bytes(await bus.query_one(step_key, final, timeout=30)))
        result = EpisodeResult.from_bytes((await results.get(timeout=10)).payload)
        return spec, obs, result


@pytest.mark.slow
def test_sim_serves_a_benchmark_scene_to_a_client(children: Children, endpoint: str) -> None:
    sim = children.start(
        "-m", "commcp_apps", "sim", "--run", RUN, "--listen", endpoint, "--robots.count=1", "--scene.seed=5"
    )
    spec, obs, result = asyncio.run(asyncio.wait_for(drive(endpoint), 90))
    first, moved, last = obs
    assert first.sim_time == 0.0 and first.rgb.shape == (240, 320, 3) and first.visible
    assert moved.blocked or moved.pose[0] < spec.bounds[2]  # never through the outer wall
    assert moved.pose[0] <= spec.bounds[2] and moved.path_length <= spec.time.step_length + 1e-6
    expected = action_duration(Pose2D(*first.pose), Pose2D(*moved.pose), moved.path_length, spec.time.speed)
    assert moved.sim_time == pytest.approx(expected)
    assert last.done
    assert len(result.questions) == 3 and result.robots[0].path_length == pytest.approx(moved.path_length)
    answered = [r for r in result.questions if r.letter]
    assert [r.qid for r in answered] == [spec.questions[0].qid]
    assert answered[0].time_answered == pytest.approx(moved.sim_time)
    assert result.completion_time == pytest.approx(moved.sim_time)
    assert sim.wait(timeout=15) == 0
