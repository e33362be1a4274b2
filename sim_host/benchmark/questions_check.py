"""An independent check of generated questions against the scene's ground truth.

Written apart from the generator on purpose (it shares none of its helpers): it parses
the subject and room back out of each question's text, finds every object of the scene
the words could denote, requires exactly one (or, for counting and existence, counts and
looks itself), recomputes the answer value and maps it to the choices case-insensitively,
as the oracle VLM does. It also checks the evidence ids against the oracle contract.
"""

from __future__ import annotations

import re

from commcp_runtime.schema import GroundedQuestion
from sim_host.world.model import Scene, SceneObject

_LOCATION = re.compile(r"^Where is the (?P<subject>[a-z ]+)\?$")
_IDENTIFY = re.compile(r"^What colour is the (?P<subject>[a-z ]+) in (?P<room>[a-z0-9 ]+)\?$")
_COUNT = re.compile(r"^How many (?P<plural>[a-z ]+) are there in (?P<room>[a-z0-9 ]+)\?$")
_EXISTS = re.compile(r"^(?:Is there an?|Is there any|Are there any) (?P<category>[a-z ]+) in (?P<room>[a-z0-9 ]+)\?$")
_STATE = re.compile(
    r"^Is the (?P<subject>[a-z ]+) in (?P<room>[a-z0-9 ]+) "
    r"(?P<first>[a-z]+) or (?P<second>[a-z]+)\?$"
)


class CheckFailure(AssertionError):
    """A question disagrees with its scene."""


def _room(scene: Scene, words: str) -> str:
    name = words.removeprefix("the ")
    if name not in {r.name for r in scene.rooms}:
        raise CheckFailure(f"no room {name!r} in {scene.scene_id}")
    return name


def _names(scene: Scene, obj: SceneObject) -> set[str]:
    """Every way the question texts may refer to ``obj``."""
    names = {obj.category, f"{obj.colour} {obj.category}"}
    if obj.host:
        host = next(o for o in scene.objects if o.instance_id == obj.host)
        names |= {f"{obj.category} {prep} the {host.category}" for prep in ("on", "by")}
    return names


def _the_one(scene: Scene, subject: str, room: str | None) -> SceneObject:
    fits = [o for o in scene.objects if (room is None or o.room == room) and subject in _names(scene, o)]
    if len(fits) != 1:
        raise CheckFailure(f"{subject!r} in {room or 'the scene'} fits {len(fits)} objects")
    return fits[0]


def _match(text: str, pattern: re.Pattern[str]) -> re.Match[str]:
    found = pattern.match(text)
    if found is None:
        raise CheckFailure(f"unexpected question text {text!r}")
    return found


def _single(scene: Scene, spec: GroundedQuestion, obj: SceneObject) -> None:
    if spec.evidence_ids != (obj.instance_id,):
        raise CheckFailure(f"{spec.qid}: evidence {spec.evidence_ids} is not the subject {obj.instance_id}")


def true_value(scene: Scene, spec: GroundedQuestion) -> str:
    """The correct answer value of ``spec``, worked out from the scene alone."""
    text = spec.text
    if spec.qtype == "location":
        obj = _the_one(scene, _match(text, _LOCATION)["subject"], None)
        _single(scene, spec, obj)
        return obj.room
    if spec.qtype == "identification":
        found = _match(text, _IDENTIFY)
        obj = _the_one(scene, found["subject"], _room(scene, found["room"]))
        _single(scene, spec, obj)
        return obj.colour
    if spec.qtype == "state":
        found = _match(text, _STATE)
        obj = _the_one(scene, found["subject"], _room(scene, found["room"]))
        _single(scene, spec, obj)
        if {found["first"], found["second"]} != {c.lower() for c in spec.choices}:
            raise CheckFailure(f"{spec.qid}: choices {spec.choices} are not the asked states")
        return obj.state
    if spec.qtype == "counting":
        return _count(scene, spec)
    if spec.qtype == "existence":
        return _exists(scene, spec)
    raise CheckFailure(f"unknown question type {spec.qtype!r}")


def _plurals(category: str) -> set[str]:
    """Spellings a plural of ``category`` may take (a superset is fine: names differ)."""
    return {
        category,
        category + "s",
        category + "es",
        category[:-1] + "ies",
        category[:-2] + "ves",
        category[:-1] + "ves",
    }


def _count(scene: Scene, spec: GroundedQuestion) -> str:
    found = _match(spec.text, _COUNT)
    room = _room(scene, found["room"])
    words = found["plural"]
    counted = [o for o in scene.objects if o.room == room and words in _plurals(o.category)]
    categories = {o.category for o in counted}
    if categories != set(spec.target_categories) or room != spec.room:
        raise CheckFailure(f"{spec.qid}: {words!r} in {room} is {categories}")
    if sorted(o.instance_id for o in counted) != sorted(spec.evidence_ids):
        raise CheckFailure(f"{spec.qid}: evidence is not every counted object")
    return str(len(counted))


def _exists(scene: Scene, spec: GroundedQuestion) -> str:
    found = _match(spec.text, _EXISTS)
    room, category = _room(scene, found["room"]), found["category"]
    if room != spec.room or spec.target_categories != (category,):
        raise CheckFailure(f"{spec.qid}: room / target do not match the text")
    here = {o.instance_id: o for o in scene.objects if o.room == room}
    matches = {i for i, o in here.items() if o.category == category}
    evidence = set(spec.evidence_ids)
    if not evidence <= set(here):
        raise CheckFailure(f"{spec.qid}: evidence outside {room}")
    if matches and not evidence <= matches:
        raise CheckFailure(f"{spec.qid}: yes-evidence is not the asked object")
    if not matches and not 2 <= len(evidence) <= 4:
        raise CheckFailure(f"{spec.qid}: no-evidence needs 2-4 objects of the room")
    return "Yes" if matches else "No"


def check_question(scene: Scene, spec: GroundedQuestion, letter: str) -> None:
    """Raise :class:`CheckFailure` unless ``letter`` is the one right choice of ``spec``."""
    lowered = [c.lower() for c in spec.choices]
    if len(set(lowered)) != len(lowered):
        raise CheckFailure(f"{spec.qid}: duplicate choices {spec.choices}")
    value = true_value(scene, spec).lower()
    right = [i for i, c in enumerate(lowered) if c == value]
    if len(right) != 1:
        raise CheckFailure(f"{spec.qid}: {len(right)} choices equal the truth {value!r}")
    expected = "ABCD"[right[0]]
    if letter != expected:
        raise CheckFailure(f"{spec.qid}: stored {letter}, the scene says {expected}")
