"""What the oracle's context shows about a question: the value, its quality, its instances.

Context contract (built by agents; the truth channel of the simulated model, never read
by real backends): Q (question) = {"qid", "owner", "qtype", "text", "choices",
"target_categories", "evidence_ids", "attribute", "room"}; O (object sighting) =
{"instance_id", "category", "colour", "position", "room", "state", "pixels"}. An answer
context is {"question": Q, "visible": [O] (this view), "seen": [O] (the robot's best
sighting so far of each instance it has detected, for the question's evidence and
target categories; optional), "image_pixels": int (optional, default 320 x 240)}.

Per question type (quality ``q`` in [0, 1]; see :func:`standin.sighting_quality`):

- location / identification / state: the best *visible* evidence object; its room,
  colour or state; ``q`` its sighting quality.
- counting: the evidence instances detected so far (visible or seen), counted;
  ``q`` = (share of the evidence detected)² x (their mean quality). A partial view counts
  too few and is not trusted (2 of 3 chairs: 0.44).
- existence: "yes" when an object of a target category in the question's room has been
  detected (``q`` its quality); else "no" from the other objects detected in that room,
  ``q`` = ``absence_weight`` x min(1, their number / ``room_objects``) x their mean
  quality (not seeing something is weaker evidence than seeing it). Alike for "yes"
  and "no" questions: a robot that has looked around a room without seeing the target
  believes "no", whether the target is there or not (a miss).

Nothing detected: no value, ``q = 0``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from commcp_runtime.errors import CommCPError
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


def parse_view(context: dict[str, Any], min_pixels: int) -> View:
    question = field(context, "question", dict, str(context.get("kind")))
    for key, kind in (("choices", list), ("target_categories", list), ("evidence_ids", list)):
        field(question, key, kind, "question")
    field(question, "qtype", str, "question")
    pixels = context.get("image_pixels", DEFAULT_IMAGE_PIXELS)
    if not isinstance(pixels, int) or pixels <= 0:
        raise CommCPError(f"oracle context: image_pixels must be a positive integer, got {pixels!r}")
    return View(
        question, _objects(context, "visible", min_pixels, True), _objects(context, "seen", min_pixels, False), pixels
    )


def question_evidence(view: View, params: StandInParams) -> Evidence:
    """The value the view supports for its question, with quality and instances."""
    pixel_scale, room_objects, absence_weight = params.pixel_scale, params.room_objects, params.absence_weight
    q = view.question
    evidence = set(q["evidence_ids"])
    targets = {norm(t) for t in q["target_categories"]}

    def quality(obj: dict[str, Any]) -> float:
        return sighting_quality(int(obj.get("pixels", 0)), view.image_pixels, pixel_scale)

    qtype = q["qtype"]
    if qtype in ("location", "identification", "state"):
        attribute = {"location": "room", "identification": "colour", "state": "state"}[qtype]
        shown = [o for o in view.visible if o["instance_id"] in evidence]
        if not shown:
            return Evidence(None, 0.0, ())
        best = max(shown, key=lambda o: (quality(o), -o["instance_id"]))
        return Evidence(str(best.get(attribute, "")), quality(best), (best["instance_id"],))
    detected = view.detected()
    if qtype == "existence":
        room = norm(q.get("room", ""))
        hits = [o for o in detected.values() if norm(o["category"]) in targets and norm(o.get("room")) == room]
        if hits:
            best = max(hits, key=lambda o: (quality(o), -o["instance_id"]))
            return Evidence("yes", quality(best), (best["instance_id"],))
        in_room = sorted(i for i, o in detected.items() if norm(o.get("room")) == room)
        if not in_room:
            return Evidence(None, 0.0, ())
        share = min(1.0, len(in_room) / room_objects)
        mean_quality = sum(quality(detected[i]) for i in in_room) / len(in_room)
        return Evidence("no", absence_weight * share * mean_quality, tuple(in_room))
    if qtype != "counting":
        raise CommCPError(f"oracle context: unknown question type {qtype!r}")
    found = sorted(i for i in detected if i in evidence)
    if not found:
        return Evidence(None, 0.0, ())
    share = len(found) / len(evidence)
    mean_quality = sum(quality(detected[i]) for i in found) / len(found)
    count = sum(norm(detected[i]["category"]) in targets for i in found)
    return Evidence(str(count), share**2 * mean_quality, tuple(found))
