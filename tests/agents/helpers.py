"""Tiny episode specs, and a brain asking a model client, for agent tests."""

from __future__ import annotations

from typing import Any

import numpy as np

from agents.agent import AgentBrain
from agents.communication import RelevanceJudge
from agents.exploration import Explorer
from agents.mapping.discs import disc_mask
from agents.methods import METHODS
from agents.seeds import Streams
from agents.vision import VisionModel
from commcp_runtime import keys
from commcp_runtime.bus import Bus
from commcp_runtime.config import AgentConfig
from commcp_runtime.schema import (
    AnswerKey,
    CalibratedMessage,
    CameraSpec,
    EpisodeSpec,
    QuestionSpec,
    RobotSpec,
    RoomObjects,
    SharedAnswer,
    TimeModel,
)
from tests.fakes import messages


def question(qid: str, owner: str, target: str = "pillow") -> QuestionSpec:
    return QuestionSpec(
        qid=qid,
        owner=owner,
        qtype="identification",
        text=f"What colour is the {target}?",
        choices=("red", "blue", "green", "white"),
        target_categories=(target,),
        attribute="colour",
        room="",
    )


def episode(run: str = "t") -> EpisodeSpec:
    return EpisodeSpec(
        run=run,
        sender="sim",
        seq=0,
        sim_time=0.0,
        scene_id="tiny",
        area_m2=100.0,
        bounds=(0.0, 0.0, 10.0, 10.0),
        rooms=("bedroom 1",),
        robots=(RobotSpec(rid="r0", start=(1.0, 1.0, 0.0)), RobotSpec(rid="r1", start=(8.0, 8.0, 0.0))),
        questions=(question("q0", "r0"), question("q1", "r1", "tv")),
        time=TimeModel(mode="sim", speed=1.0, message_rate=1.0, t_max=750.0, step_length=3.0),
        camera=CameraSpec(width=64, height=48, hfov_deg=120.0, height_m=1.5, tilt_deg=-30.0, max_depth_m=10.0),
    )


def r0_message(seq: int) -> CalibratedMessage:
    """r0's message to r1 about q1: a black tv (instance 7) it may be."""
    tv = messages.seen(7, colour="black")
    return messages.message(seq, "r0", "r1", possible_targets=(tv,), text="I see tv", sim_time=3.0)


def r0_answer(seq: int) -> SharedAnswer:
    """r0's answer B (confidence 0.95) to r1's q1."""
    return messages.answer(seq, "r0", "r1", sim_time=3.0)


def serve_answer_key(bus: Bus, spec: EpisodeSpec, objects: dict[str, tuple[int, ...]]) -> None:
    """Serve the answer key of ``spec``'s run on ``bus``, as the sim host does for the worker."""
    rooms = tuple(RoomObjects(room=room, objects=objects.get(room, ())) for room in spec.rooms)
    key = AnswerKey(run=spec.run, sender="sim", seq=0, sim_time=0.0, scene_id=spec.scene_id, rooms=rooms)

    async def handler(_key: str, _payload: bytes) -> bytes:
        return key.to_bytes()

    bus.queryable(keys.sim_answer_key(spec.run), handler)


def commcp_brain(client: Any, spec: EpisodeSpec | None = None, seed: int = 1) -> AgentBrain:
    """r0's CommCP brain asking ``client`` (an inference client or a stand-in) for its prompts."""
    return AgentBrain(
        "r0",
        spec or episode(),
        AgentConfig(method="commcp"),
        METHODS["commcp"],
        VisionModel(client, seed),
        RelevanceJudge(client, seed),
        None,
        Streams("tiny", 0, "r0"),
        use_tsdf=False,
    )


def patchy_map(ex: Explorer) -> None:
    """A partly seen map with many frontiers: two overlapping seen discs (one frontier
    along their rim) with small unexplored holes on a 1 m lattice inside them (a few
    frontiers around each: 81 in all)."""
    seen = disc_mask(ex.spec, 4.0, 5.0, 3.0) | disc_mask(ex.spec, 6.5, 5.0, 2.0)
    ex.grids.floor_seen |= seen
    ex.grids.explored |= seen
    for x in np.arange(1.5, 8.5, 1.0):
        for y in np.arange(2.5, 8.0, 1.0):
            around = disc_mask(ex.spec, float(x), float(y), 0.6)
            if (seen & around).sum() == around.sum():  # well inside the discs
                ex.grids.explored &= ~disc_mask(ex.spec, float(x), float(y), 0.25)
