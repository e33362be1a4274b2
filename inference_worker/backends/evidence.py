"""What the oracle's context shows about a question: the value, its quality, its instances.

Context contract (built by agents from what they perceived; the worker adds the run's
answer key, which no agent reads): Q (question, as worded) = {"qid", "owner", "qtype",
"text", "choices", "target_categories", "attribute", "room"}; O (object sighting) =
{"instance_id", "category", "colour", "position", "room", "state", "pixels"}. An answer
context is {"question": Q, "visible": [O] (this view), "seen": [O] (the robot's best
sighting so far of each instance it has detected of the question's target categories or
in the question's room; optional), "image_pixels": int (optional, default 320 x 240),
"scene_id": the episode's scene (optional; the worker checks the key against it),
"answer_key": {"scene_id", "rooms": {room: [instance ids]}} (added by the worker,
:mod:`inference_worker.answer_keys`)}. The evidence ids of a question are nowhere in it.

Per question type (quality ``q`` in [0, 1]; see :func:`standin.sighting_quality`):

- location / identification / state: the question's object is resolved from its wording
  among the *visible* objects, as a VLM reads it: an object of a target category, of a
  colour the wording names (if it names one; colour is seen), best seen first. A room the
  wording names (one of the key's rooms) is not seen for certain: a candidate in another
  room has its quality scaled by ``1 - room_recognition``. So a same-category distractor
  in view can be taken for the subject: a confident wrong answer.
- counting: the objects of a target category detected in the question's room, counted;
  ``q`` = coverage ** ``count_exponent`` x their mean quality, where coverage is the share
  of the room's objects (the answer key) the robot has detected. A robot that has seen
  little of the room counts too few and is not trusted; how many true instances are
  still unseen plays no part.
- existence: "yes" when an object of a target category in the question's room has been
  detected (``q`` its quality); else "no", ``q`` = ``absence_weight`` x coverage x the
  mean quality of the room's detected objects (not seeing something is weaker evidence
  than seeing it). Alike for "yes" and "no" questions: a robot that has looked around a
  room without seeing the target believes "no", whether the target is there or not.

Nothing detected: no value, ``q = 0``.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any

from commcp_runtime.errors import CommCPError
from commcp_runtime.household import COLOURS
from inference_worker.backends.standin import StandInParams, sighting_quality

DEFAULT_IMAGE_PIXELS = 320 * 240


@dataclass(frozen=True)
class Evidence:
    """The value the view supports (None: nothing), its quality, and its instance ids."""

    value: str | None
    quality: float
    instances: tuple[int, ...]


@dataclass(frozen=True)
class View:
    """An answer-style context, checked: the question, the sightings, the image size."""

    question: dict[str, Any]
    visible: list[dict[str, Any]]
    seen: list[dict[str, Any]]
    image_pixels: int
    rooms: dict[str, frozenset[int]] | None = None  # the answer key: each room's objects

    def detected(self) -> dict[int, dict[str, Any]]:
        """Every instance detected so far: its best sighting (most pixels)."""
        best: dict[int, dict[str, Any]] = {}
        for obj in [*self.seen, *self.visible]:
            iid = obj["instance_id"]
            if iid not in best or int(obj.get("pixels", 0)) > int(best[iid].get("pixels", 0)):
                best[iid] = obj
        return best


def field(mapping: Any, key: str, kind: type | tuple[type, ...], where: str) -> Any:
    if not isinstance(mapping, dict) or key not in mapping:
        raise CommCPError(f"oracle context: {where} needs the field {key!r}")
    value = mapping[key]
    if not isinstance(value, kind):
        raise CommCPError(f"oracle context: {where}.{key} has type {type(value).__name__}")
    return value


def norm(text: object) -> str:
    return " ".join(str(text).lower().replace("_", " ").split())


def _objects(context: dict[str, Any], key: str, min_pixels: int, required: bool) -> list[dict[str, Any]]:
    if not required and key not in context:
        return []
    objects = field(context, key, list, str(context.get("kind")))
    for obj in objects:
        field(obj, "instance_id", int, f"{key} object")
        field(obj, "category", str, f"{key} object")
    return [o for o in objects if int(o.get("pixels", min_pixels)) >= min_pixels]


def _rooms(context: dict[str, Any]) -> dict[str, frozenset[int]] | None:
    if "answer_key" not in context:
        return None
    key = field(context, "answer_key", dict, "context")
    rooms = field(key, "rooms", dict, "answer_key")
    return {norm(room): frozenset(int(i) for i in ids) for room, ids in rooms.items()}


def parse_view(context: dict[str, Any], min_pixels: int) -> View:
    question = field(context, "question", dict, str(context.get("kind")))
    for key, kind in (("choices", list), ("target_categories", list)):
        field(question, key, kind, "question")
    field(question, "qtype", str, "question")
    pixels = context.get("image_pixels", DEFAULT_IMAGE_PIXELS)
    if not isinstance(pixels, int) or pixels <= 0:
        raise CommCPError(f"oracle context: image_pixels must be a positive integer, got {pixels!r}")
    visible = _objects(context, "visible", min_pixels, True)
    return View(question, visible, _objects(context, "seen", min_pixels, False), pixels, _rooms(context))


def _words(text: str, phrase: str) -> bool:
    return re.search(rf"(?<![a-z0-9]){re.escape(phrase)}(?![a-z0-9])", text) is not None


def named_room(text: str, rooms: dict[str, frozenset[int]]) -> str | None:
    """The room the wording names (the longest room name in it: "bedroom 2" over "bedroom")."""
    named = [room for room in rooms if _words(norm(text), room)]
    return max(named, key=lambda r: (len(r), r)) if named else None


def named_colours(text: str) -> set[str]:
    """The colour words of the wording."""
    return {c for c in (norm(c) for c in COLOURS) if _words(norm(text), c)}


class Observer:
    """How the simulated VLM reads one view for its question (see the module docstring)."""

    def __init__(self, view: View, params: StandInParams) -> None:
        self.view, self.params = view, params
        self.q = view.question
        self.targets = {norm(t) for t in self.q["target_categories"]}

    def quality(self, obj: dict[str, Any]) -> float:
        return sighting_quality(int(obj.get("pixels", 0)), self.view.image_pixels, self.params.pixel_scale)

    def key_rooms(self) -> dict[str, frozenset[int]]:
        if self.view.rooms is None:
            raise CommCPError(f"oracle context: no answer key for a {self.q['qtype']} question")
        return self.view.rooms

    def room_objects(self) -> frozenset[int]:
        """The objects of the question's room (the answer key)."""
        room = norm(self.q.get("room", ""))
        rooms = self.key_rooms()
        if room not in rooms:
            raise CommCPError(f"oracle context: the answer key has no room {room!r}")
        return rooms[room]

    def subject(self) -> Evidence:
        """The visible object the wording seems to name, its attribute and quality."""
        qtype, text = self.q["qtype"], str(self.q.get("text", ""))
        colours = named_colours(text)
        shown = [o for o in self.view.visible if norm(o["category"]) in self.targets]
        shown = [o for o in shown if not colours or norm(o.get("colour")) in colours]
        room = None if qtype == "location" else named_room(text, self.key_rooms())
        if not shown:
            return Evidence(None, 0.0, ())

        def believed(obj: dict[str, Any]) -> float:
            elsewhere = room is not None and norm(obj.get("room")) != room
            return self.quality(obj) * (1.0 - self.params.room_recognition if elsewhere else 1.0)

        best = max(shown, key=lambda o: (believed(o), -o["instance_id"]))
        attribute = {"location": "room", "identification": "colour", "state": "state"}[qtype]
        return Evidence(str(best.get(attribute, "")), believed(best), (best["instance_id"],))

    def in_room(self) -> tuple[dict[int, dict[str, Any]], float]:
        """The detections in the question's room, and the share of its objects they cover."""
        objects, room = self.room_objects(), norm(self.q.get("room", ""))
        detected = self.view.detected()
        found = {i: o for i, o in detected.items() if norm(o.get("room")) == room}
        coverage = len(objects & set(detected)) / len(objects) if objects else 0.0
        return found, coverage

    def mean_quality(self, objects: list[dict[str, Any]]) -> float:
        return sum(self.quality(o) for o in objects) / len(objects)

    def existence(self) -> Evidence:
        found, coverage = self.in_room()
        hits = [o for o in found.values() if norm(o["category"]) in self.targets]
        if hits:
            best = max(hits, key=lambda o: (self.quality(o), -o["instance_id"]))
            return Evidence("yes", self.quality(best), (best["instance_id"],))
        if not found or coverage <= 0:
            return Evidence(None, 0.0, ())
        quality = self.params.absence_weight * coverage * self.mean_quality(list(found.values()))
        return Evidence("no", quality, tuple(sorted(found)))

    def counting(self) -> Evidence:
        found, coverage = self.in_room()
        counted = sorted(i for i, o in found.items() if norm(o["category"]) in self.targets)
        if not found or coverage <= 0:
            return Evidence(None, 0.0, ())
        basis = [found[i] for i in counted] or list(found.values())
        quality = coverage**self.params.count_exponent * self.mean_quality(basis)
        return Evidence(str(len(counted)), quality, tuple(counted) or tuple(sorted(found)))


def question_evidence(view: View, params: StandInParams) -> Evidence:
    """The value the view supports for its question, with quality and instances."""
    observer, qtype = Observer(view, params), view.question["qtype"]
    if qtype in ("location", "identification", "state"):
        return observer.subject()
    if qtype == "existence":
        return observer.existence()
    if qtype == "counting":
        return observer.counting()
    raise CommCPError(f"oracle context: unknown question type {qtype!r}")
