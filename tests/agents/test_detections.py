"""What an agent sends the model about a counting or existence question: its own sightings,
chosen by the question's wording (target categories, room), never by the ground truth."""

from __future__ import annotations

import dataclasses

from agents.state import Detections
from commcp_runtime.schema import ObjectInfo

from .helpers import question


def sighting(iid: int, category: str, room: str, pixels: int = 100) -> ObjectInfo:
    return ObjectInfo(
        instance_id=iid, category=category, colour="red", position=(1.0, 1.0, 0.5), room=room, state="", pixels=pixels
    )


def test_counting_and_existence_get_the_targets_and_the_rooms_objects() -> None:
    seen = Detections()
    seen.add([sighting(1, "chair", "kitchen"), sighting(2, "table", "kitchen"), sighting(3, "chair", "hall")])
    seen.add([sighting(4, "bed", "bedroom"), sighting(1, "chair", "kitchen", pixels=300)])
    counting = dataclasses.replace(
        question("qc", "r0", "chair"), qtype="counting", text="How many chairs are there in the kitchen?",
        choices=("1", "2", "3", "4"), attribute="count", room="kitchen",
    )  # fmt: skip
    sent = seen.for_question(counting)
    assert [o.instance_id for o in sent] == [1, 2, 3]  # the chairs anywhere, the kitchen's objects
    assert sent[0].pixels == 300  # each instance's best sighting
    existence = dataclasses.replace(counting, qtype="existence", choices=("Yes", "No"), attribute="exists")
    assert [o.instance_id for o in seen.for_question(existence)] == [1, 2, 3]
    assert seen.for_question(question("qi", "r0", "chair")) == ()  # the others use this view only
