"""No ground-truth attribute (colour, state, room) of a seen object reaches any prompt, and
no query's context carries what needs the ground truth (evidence ids, correct letters).

A query's ``context`` holds what the robot perceived (its sightings, for the stand-in to
play a VLM with); the prompt text is what a real model reads, and it must not be handed
the answer. The answer key reaches the stand-in from the sim host, never from an agent."""

from __future__ import annotations

import asyncio
from typing import Any, cast

import numpy as np

from commcp_runtime.schema import ObjectInfo, Observation, Request
from tests.fakes.models import RecordingClient

from .helpers import commcp_brain, episode

COLOUR, ROOM, STATE = "vermilion", "scullery seven", "closed"


def observation() -> Observation:
    h, w = 48, 64
    objs = tuple(
        ObjectInfo(
            instance_id=i, category=c, colour=COLOUR, position=(3.0 + i, 1.5, 0.5), room=ROOM, state=STATE, pixels=400
        )
        for i, c in ((7, "pillow"), (8, "bed"), (9, "wardrobe"))
    )
    return Observation(
        run="t",
        sender="sim",
        seq=0,
        sim_time=0.0,
        robot="r0",
        step=0,
        pose=(1.0, 1.0, 0.0),
        rgb=np.zeros((h, w, 3), np.uint8),
        depth=np.full((h, w), 3.0, np.float32),
        instance=np.zeros((h, w), np.int32),
        visible=objs,
        marks=(),
        path_length=0.0,
        reason="",
    )


def test_no_ground_truth_attribute_reaches_a_prompt() -> None:
    client = RecordingClient()
    spec = episode()
    brain = commcp_brain(cast(Any, client), spec)
    brain.receive(
        [
            Request(
                run="t",
                sender="r1",
                seq=0,
                sim_time=0.0,
                qid="q1",
                question="Is the tv on?",
                target_categories=("tv",),
                withdrawn=False,
            )
        ],
        0.0,
    )
    asyncio.run(brain.think(observation()))
    kinds = {c.get("kind") for c in client.contexts}
    assert {"answer", "view_relevance", "object_relevance"} <= kinds  # the VLM and the LLM roles were asked
    assert client.prompts and all(COLOUR not in p and ROOM not in p and STATE not in p for p in client.prompts)
    assert any("pillow" in p for p in client.prompts)  # the detections themselves are named
    assert any(COLOUR in str(c) for c in client.contexts)  # the sightings, as perceived
    sent = {k for c in client.contexts for k in json_keys(c)}
    assert not sent & TRUTH_FIELDS, sent & TRUTH_FIELDS


TRUTH_FIELDS = frozenset({"evidence_ids", "correct_letter", "truth", "correct", "answer_key"})


def json_keys(value: Any) -> set[str]:
    if isinstance(value, dict):
        return set(value) | {k for v in value.values() for k in json_keys(v)}
    if isinstance(value, list | tuple):
        return {k for v in value for k in json_keys(v)}
    return set()
