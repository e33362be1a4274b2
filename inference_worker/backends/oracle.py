"""Oracle backend: a simulated LLM/VLM that answers from ground truth carried in ``context``.

Everything it returns is simulated; ``is_oracle`` is True and generated text starts with
``[oracle]``. The prompt text is ignored: only ``context``, ``options`` and ``seed`` count.

Context contract (built by agents; ``context["kind"]`` picks the query)
----------------------------------------------------------------------
Q (question) = {"qid", "owner", "qtype": location|identification|counting|existence|state,
"text", "choices": [str, ...], "target_categories": [str, ...], "evidence_ids": [int, ...],
"attribute": room|colour|count|exists|state, "room": "" or a room name}.
O (observed object) = {"instance_id": int, "category", "colour", "position": [x, y, z],
"room", "state", "pixels": int}. Objects with fewer than ``min_pixels`` pixels are unseen.

- ``"answer"``: {"question": Q, "visible": [O]}; options = one letter per choice, in
  order. The truth comes from the visible evidence objects (``evidence_ids``): location →
  its room, identification → its colour, state → its state, counting → the number of
  visible evidence objects of a target category (only when every evidence id is
  visible), existence → "yes" when a visible object of a target category is in
  ``room``, "no" when all evidence objects (the room's furniture) are visible and none
  matches. The value is matched to a choice case-insensitively (numbers also as words).
  No visible evidence (or no matching choice) → uninformed.
- ``"view_relevance"``: same context, options ("Yes", "No"): Yes iff the answer can be
  derived from the view. Rel = P(Yes).
- ``"explore_worth"``: same context, options ("Yes", "No"): Yes iff a visible object is
  related (``household.relation`` "A" or "B") to a target category.
- ``"direction"``: adds "points": [{"letter", "x", "y"}]; options = letters. Each point
  scores ``target_weight`` per visible target-category object and 1 per other related
  object within ``direction_radius`` metres (x/y); the best point is the truth,
  uninformed when every score is 0.
- ``"object_relevance"``: {"observed": O, "request": {"qid", "target_categories"}},
  options ("A", "B", "C", "D"): the strongest ``household.relation(observed, target)``
  over the targets (A same object, B highly relevant, C not strongly related, D
  structural).

Noise and overconfidence model
------------------------------
Informed query (truth known): the oracle believes the true option with probability
``accuracy`` (default 0.9), else a uniformly chosen wrong one. Uninformed: it believes a
uniformly random option (chance accuracy). Reported probabilities are
``softmax((noise + margin·onehot(belief)) / temperature)`` with ``noise ~
N(0, logit_noise²)`` per option; ``margin`` = 2.5 informed, ``blind_margin`` = 1.0
uninformed, ``logit_noise`` = 0.5, ``temperature`` = 0.5 (< 1: sharpened). Mean reported
top probability with four options: about 0.95 informed (accuracy 0.9) and 0.66
uninformed (accuracy 0.25); with two: 0.98 and 0.84 (accuracy 0.5). Overconfident, as
raw LLM probabilities are, so conformal calibration has something to fix; a higher
``temperature`` makes it less so.

Randomness: a numpy Generator seeded by SHA-256 of (seed, context, options) in canonical
JSON, so batching, replicas and process restarts never change a result.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from commcp_runtime.errors import CommCPError
from commcp_runtime.household import relation
from inference_worker.backends.base import (
    ChoiceItem,
    GenerateItem,
    register_backend,
    validate_choice_item,
    validate_generate_item,
)

RELATION_WORDS = {
    "A": "is the same kind of object as",
    "B": "is highly relevant to",
    "C": "is not strongly related to",
    "D": "is a structural or common feature, not informative about",
}
NUMBER_WORDS = ("zero", "one", "two", "three", "four", "five", "six", "seven", "eight",
                "nine", "ten")  # fmt: skip


@dataclass(frozen=True)
class Truth:
    """What the oracle knows for one query: the true option's index (None: uninformed)."""

    index: int | None
    explanation: str


@dataclass(frozen=True)
class Scene:
    """The parts of an answer-style context the kinds share."""

    question: dict[str, Any]
    visible: list[dict[str, Any]]


def _field(mapping: Any, key: str, kind: type | tuple[type, ...], where: str) -> Any:
    if not isinstance(mapping, dict) or key not in mapping:
        raise CommCPError(f"oracle context: {where} needs the field {key!r}")
    value = mapping[key]
    if not isinstance(value, kind):
        raise CommCPError(f"oracle context: {where}.{key} has type {type(value).__name__}")
    return value


def _norm(text: object) -> str:
    return " ".join(str(text).lower().replace("_", " ").split())


def _scene(context: dict[str, Any], min_pixels: int) -> Scene:
    question = _field(context, "question", dict, context["kind"])
    for key, kind in (("choices", list), ("target_categories", list), ("evidence_ids", list)):
        _field(question, key, kind, "question")
    _field(question, "qtype", str, "question")
    visible = _field(context, "visible", list, context["kind"])
    for obj in visible:
        _field(obj, "instance_id", int, "visible object")
        _field(obj, "category", str, "visible object")
    seen = [o for o in visible if int(o.get("pixels", min_pixels)) >= min_pixels]
    return Scene(question, seen)


def true_value(scene: Scene) -> str | None:
    """The question's answer as derived from the visible objects, or None."""
    q, visible = scene.question, scene.visible
    evidence = set(q["evidence_ids"])
    seen_ev = [o for o in visible if o["instance_id"] in evidence]
    all_seen = bool(evidence) and evidence <= {o["instance_id"] for o in visible}
    targets = {_norm(t) for t in q["target_categories"]}
    qtype = q["qtype"]
    if qtype in ("location", "identification", "state"):
        key = {"location": "room", "identification": "colour", "state": "state"}[qtype]
        return str(seen_ev[0].get(key, "")) if seen_ev else None
    if qtype == "counting":
        return str(sum(_norm(o["category"]) in targets for o in seen_ev)) if all_seen else None
    if qtype == "existence":
        room = _norm(q.get("room", ""))
        if any(_norm(o["category"]) in targets and _norm(o.get("room")) == room for o in visible):
            return "yes"
        return "no" if all_seen else None
    raise CommCPError(f"oracle context: unknown question type {qtype!r}")


def choice_index(choices: list[Any], value: str) -> int | None:
    """Index of the choice equal to ``value`` (case-insensitive; numbers also as words)."""
    wanted = {_norm(value)}
    if value.isdigit() and int(value) < len(NUMBER_WORDS):
        wanted.add(NUMBER_WORDS[int(value)])
    matches = [i for i, c in enumerate(choices) if _norm(c) in wanted]
    return matches[0] if matches else None


def _option(options: tuple[str, ...], label: str, kind: str) -> int:
    lowered = [o.strip().lower() for o in options]
    if label.lower() not in lowered:
        raise CommCPError(f"oracle {kind} query needs option {label!r}, got {list(options)}")
    return lowered.index(label.lower())


def _related(category: str, targets: list[str]) -> str:
    """The strongest relation of ``category`` to any target (A strongest, D weakest)."""
    return min((relation(category, t) for t in targets), default="C")


@register_backend("oracle")
class OracleBackend:
    """Simulated LLM/VLM answering from ground truth; see the module docstring."""

    is_oracle = True

    def __init__(
        self,
        name: str = "oracle",
        accuracy: float = 0.9,
        margin: float = 2.5,
        blind_margin: float = 1.0,
        logit_noise: float = 0.5,
        temperature: float = 0.5,
        direction_radius: float = 2.5,
        target_weight: float = 10.0,
        min_pixels: int = 1,
    ) -> None:
        if not 0.0 <= accuracy <= 1.0 or temperature <= 0 or logit_noise < 0:
            raise CommCPError("oracle: accuracy must be in [0, 1], temperature > 0, noise >= 0")
        self.name = name
        self.accuracy = accuracy
        self.margin, self.blind_margin = margin, blind_margin
        self.logit_noise, self.temperature = logit_noise, temperature
        self.direction_radius, self.target_weight = direction_radius, target_weight
        self.min_pixels = min_pixels
        self._kinds: dict[str, Callable[[dict[str, Any], tuple[str, ...]], Truth]] = {
            "answer": self._answer,
            "view_relevance": self._view_relevance,
            "explore_worth": self._explore_worth,
            "direction": self._direction,
            "object_relevance": self._object_relevance,
        }

    # ---- the Backend protocol ------------------------------------------------------

    def choice_batch(self, items: list[ChoiceItem]) -> list[list[float]]:
        """Noisy, overconfident probabilities per item (independent of the batch)."""
        return [self._choice(item) for item in items]

    def generate_batch(self, items: list[GenerateItem]) -> list[str]:
        """A deterministic one-sentence analysis per item, labelled ``[oracle]``."""
        texts = []
        for item in items:
            validate_generate_item(item)
            if "kind" not in item.context:
                texts.append("[oracle] No ground truth was given with this prompt.")
                continue
            options = _implied_options(item.context)
            texts.append("[oracle] " + self.truth(item.context, options).explanation)
        return texts

    # ---- truth and noise -----------------------------------------------------------

    def truth(self, context: dict[str, Any], options: tuple[str, ...]) -> Truth:
        """The ground truth for one query (no noise)."""
        kind = context.get("kind") if isinstance(context, dict) else None
        handler = self._kinds.get(str(kind))
        if handler is None:
            raise CommCPError(
                f"oracle context needs 'kind', one of {sorted(self._kinds)}; got {kind!r}"
            )
        return handler(context, options)

    def _choice(self, item: ChoiceItem) -> list[float]:
        validate_choice_item(item)
        truth = self.truth(item.context, item.options)
        rng = np.random.default_rng(_stable_seed(item.seed, item.context, item.options))
        return self.report(truth.index, len(item.options), rng)

    def report(self, true_index: int | None, n: int, rng: np.random.Generator) -> list[float]:
        """Sample the oracle's belief and its sharpened, noisy probabilities."""
        if true_index is None:
            belief, margin = int(rng.integers(n)), self.blind_margin
        elif rng.random() < self.accuracy:
            belief, margin = true_index, self.margin
        else:
            wrong = [i for i in range(n) if i != true_index]
            belief, margin = int(rng.choice(wrong)), self.margin
        logits = self.logit_noise * rng.standard_normal(n)
        logits[belief] += margin
        scaled = logits / self.temperature
        exp = np.exp(scaled - scaled.max())
        return [float(p) for p in exp / exp.sum()]

    # ---- kinds ---------------------------------------------------------------------

    def _answer(self, context: dict[str, Any], options: tuple[str, ...]) -> Truth:
        scene = _scene(context, self.min_pixels)
        choices = scene.question["choices"]
        if len(choices) != len(options):
            raise CommCPError(
                f"oracle answer query: {len(options)} options for {len(choices)} choices"
            )
        value = true_value(scene)
        index = None if value is None else choice_index(choices, value)
        if index is None:
            return Truth(None, "The view does not show the evidence for this question.")
        return Truth(index, f"The view shows the answer: {value} (option {options[index]}).")

    def _view_relevance(self, context: dict[str, Any], options: tuple[str, ...]) -> Truth:
        scene = _scene(context, self.min_pixels)
        enough = true_value(scene) is not None
        label = "Yes" if enough else "No"
        words = "is" if enough else "is not"
        return Truth(_option(options, label, "view_relevance"), f"The view {words} enough.")

    def _explore_worth(self, context: dict[str, Any], options: tuple[str, ...]) -> Truth:
        scene = _scene(context, self.min_pixels)
        targets = scene.question["target_categories"]
        related = [
            o["category"] for o in scene.visible if _related(o["category"], targets) in ("A", "B")
        ]
        label = "Yes" if related else "No"
        text = f"Related objects in view: {', '.join(sorted(set(related))) or 'none'}."
        return Truth(_option(options, label, "explore_worth"), text)

    def _direction(self, context: dict[str, Any], options: tuple[str, ...]) -> Truth:
        scene = _scene(context, self.min_pixels)
        points = _field(context, "points", list, "direction")
        by_letter = {str(_field(p, "letter", str, "point")).lower(): p for p in points}
        scores = []
        for option in options:
            point = by_letter.get(option.strip().lower())
            if point is None:
                raise CommCPError(f"oracle direction query: no point drawn for option {option!r}")
            scores.append(self._point_score(point, scene))
        if max(scores) <= 0:
            return Truth(None, "No drawn direction shows anything related to the targets.")
        best = int(np.argmax(scores))
        return Truth(best, f"Direction {options[best]} leads toward the targets.")

    def _point_score(self, point: dict[str, Any], scene: Scene) -> float:
        x, y = float(point.get("x", math.nan)), float(point.get("y", math.nan))
        targets = scene.question["target_categories"]
        score = 0.0
        for obj in scene.visible:
            pos = obj.get("position") or [math.inf, math.inf]
            if math.hypot(float(pos[0]) - x, float(pos[1]) - y) > self.direction_radius:
                continue
            rel = _related(obj["category"], targets)
            score += self.target_weight if rel == "A" else 1.0 if rel == "B" else 0.0
        return score

    def _object_relevance(self, context: dict[str, Any], options: tuple[str, ...]) -> Truth:
        observed = _field(context, "observed", dict, "object_relevance")
        request = _field(context, "request", dict, "object_relevance")
        category = _field(observed, "category", str, "observed")
        targets = _field(request, "target_categories", list, "request")
        if not targets:
            raise CommCPError("oracle object_relevance: request has no target categories")
        letter = _related(category, targets)
        target = next(t for t in targets if relation(category, t) == letter)
        text = f"The observed {category} {RELATION_WORDS[letter]} the target {target}: {letter}."
        return Truth(_option(options, letter, "object_relevance"), text)


def _implied_options(context: dict[str, Any]) -> tuple[str, ...]:
    """The options a kind's choice query would carry (for ``generate``, which has none)."""
    kind = context.get("kind")
    if kind in ("view_relevance", "explore_worth"):
        return ("Yes", "No")
    if kind == "direction":
        points = _field(context, "points", list, "direction")
        return tuple(str(p.get("letter", "")) if isinstance(p, dict) else "" for p in points)
    if kind == "answer":
        question = _field(context, "question", dict, "answer")
        choices = _field(question, "choices", list, "question")
        return tuple(chr(ord("A") + i) for i in range(len(choices)))
    return ("A", "B", "C", "D")


def _stable_seed(seed: int, context: dict[str, Any], options: tuple[str, ...]) -> int:
    blob = json.dumps(
        {"seed": seed, "context": context, "options": list(options)},
        sort_keys=True,
        default=str,
    )
    return int.from_bytes(hashlib.sha256(blob.encode()).digest()[:16], "big")
