"""Oracle backend: a simulated LLM/VLM that answers from what the agent perceived
(``context``) and the run's answer key, which the worker adds (``answer_key_kinds``).

Everything it returns is simulated: ``is_oracle`` is True and generated text starts with
``[oracle]``. The prompt text is ignored; only ``context`` and ``options`` count, and the
query's ``seed`` is ignored too (the simulated model decodes greedily: its answer is a
function of what is in view). The model is :mod:`inference_worker.backends.standin`;
the evidence a context shows is :mod:`inference_worker.backends.evidence`.

Kinds (``context["kind"]``)
---------------------------
- ``"answer"``: options = one letter per choice. True option: the choice equal to the
  value the evidence supports (:mod:`inference_worker.backends.evidence`: the subject
  resolved from the wording, which a distractor can fool; counts and absences trusted as
  far as the question's room has been observed) (case-insensitive, numbers also as words); strength
  ``vlm_signal x quality``; confuser: the nearest colour (identification), the count one
  below (counting; one above when there is none), "yes" (existence, ``existence_yes_bias``),
  the other state (state), a fixed other room (location).
- ``"view_relevance"``: options ("Yes", "No"); P(Yes) = sigmoid((quality - mid) / width),
  the model's sense of whether the view suffices.
- ``"explore_worth"``: ("Yes", "No"): Yes iff a visible object is related
  (``household.relation`` "A" or "B") to a target category.
- ``"direction"``: adds "points": [{"letter", "x", "y"}]; each point scores
  ``target_weight`` per visible target-category object and 1 per other related object
  within ``direction_radius`` metres; the best point is the truth (none when all score 0).
- ``"object_relevance"``: {"observed": O, "request": {"qid", "target_categories"}},
  options ("A", "B", "C", "D"): the strongest ``household.relation`` over the targets,
  strength ``llm_signal``, an unrelated (C) object pulled towards B by
  ``llm_relevance_bias``; seeded by the (category, targets) pair, so one category gets
  one judgment everywhere.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from commcp_runtime.errors import CommCPError
from commcp_runtime.household import COLOURS, canonical_category, relation
from inference_worker.backends.base import (
    ChoiceItem,
    GenerateItem,
    register_backend,
    validate_choice_item,
    validate_generate_item,
)
from inference_worker.backends.evidence import Evidence, View, field, norm, parse_view, question_evidence
from inference_worker.backends.standin import (
    StandInParams,
    content_seed,
    observe,
    profile,
    sigmoid,
)

RELATION_WORDS = {
    "A": "is the same kind of object as",
    "B": "is highly relevant to",
    "C": "is not strongly related to",
    "D": "is a structural or common feature, not informative about",
}
NUMBER_WORDS = ("zero", "one", "two", "three", "four", "five", "six", "seven", "eight", "nine", "ten")


@dataclass(frozen=True)
class Truth:
    """One query as the simulated model sees it: the option the evidence supports (None:
    nothing), how strongly, the systematic confuser and its pull, the noise seed."""

    index: int | None
    explanation: str
    strength: float = 0.0
    seed: int = 0
    confuser: int | None = None
    bias: float = 0.0
    overconfidence: float = 1.0
    fixed: tuple[float, ...] | None = None  # a report given directly (view relevance)
    sample_share: float = 0.0  # share of the noise drawn from the query's sampling seed


def choice_index(choices: list[Any], value: str) -> int | None:
    """Index of the choice equal to ``value`` (case-insensitive; numbers also as words)."""
    wanted = {norm(value)}
    if value.isdigit() and int(value) < len(NUMBER_WORDS):
        wanted.add(NUMBER_WORDS[int(value)])
    matches = [i for i, c in enumerate(choices) if norm(c) in wanted]
    return matches[0] if matches else None


def _option(options: tuple[str, ...], label: str, kind: str) -> int:
    lowered = [o.strip().lower() for o in options]
    if label.lower() not in lowered:
        raise CommCPError(f"oracle {kind} query needs option {label!r}, got {list(options)}")
    return lowered.index(label.lower())


def _related(category: str, targets: list[str]) -> str:
    """The strongest relation of ``category`` to any target (A strongest, D weakest)."""
    return min((relation(category, t) for t in targets), default="C")


def _nearest_colour(choices: list[Any], true: int) -> int | None:
    rgb = {i: COLOURS.get(norm(c)) for i, c in enumerate(choices)}
    base = rgb.get(true)
    others = [(i, c) for i, c in rgb.items() if i != true and c is not None]
    if base is None or not others:
        return None
    return min(others, key=lambda ic: (sum((a - b) ** 2 for a, b in zip(ic[1], base, strict=True)), ic[0]))[0]


def answer_confuser(question: dict[str, Any], true: int, value: str) -> int | None:
    """The option the simulated VLM systematically mistakes the true one for."""
    choices, qtype = question["choices"], question["qtype"]
    if qtype == "identification":
        return _nearest_colour(choices, true)
    if qtype == "counting" and value.isdigit():
        lower, upper = choice_index(choices, str(int(value) - 1)), choice_index(choices, str(int(value) + 1))
        return lower if lower is not None else upper
    if qtype == "existence":
        return choice_index(choices, "yes")
    others = [i for i in range(len(choices)) if i != true]
    if not others:
        return None
    return others[content_seed("confuser", question.get("qid"), question.get("text")) % len(others)]


@register_backend("oracle")
class OracleBackend:
    """Simulated LLM/VLM answering from the sightings and the answer key; see the module docstring."""

    is_oracle = True
    answer_key_kinds = ("answer", "view_relevance")  # the worker adds the run's answer key to these

    def __init__(self, name: str = "oracle", params: StandInParams | None = None, path: str | None = None) -> None:
        self.name = name
        base = params or profile(name)
        self.params = base.with_file(path) if path else base
        self._kinds: dict[str, Callable[[dict[str, Any], tuple[str, ...]], Truth]] = {
            "answer": self._answer,
            "view_relevance": self._view_relevance,
            "explore_worth": self._explore_worth,
            "direction": self._direction,
            "object_relevance": self._object_relevance,
        }

    # ---- the Backend protocol ------------------------------------------------------

    def choice_batch(self, items: list[ChoiceItem]) -> list[list[float]]:
        """The simulated model's probabilities per item (independent of the batch)."""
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

    # ---- truth and report ----------------------------------------------------------

    def truth(self, context: dict[str, Any], options: tuple[str, ...]) -> Truth:
        """How the simulated model sees one query (before its noise)."""
        kind = context.get("kind") if isinstance(context, dict) else None
        handler = self._kinds.get(str(kind))
        if handler is None:
            raise CommCPError(f"oracle context needs 'kind', one of {sorted(self._kinds)}; got {kind!r}")
        return handler(context, options)

    def _choice(self, item: ChoiceItem) -> list[float]:
        validate_choice_item(item)
        return self.report(self.truth(item.context, item.options), len(item.options), item.seed)

    @staticmethod
    def report(truth: Truth, n: int, sample_seed: int = 0) -> list[float]:
        """The reported probabilities for one query (see :func:`standin.observe`); a truth
        with a ``sample_share`` draws that share of its noise from ``sample_seed`` too."""
        if truth.fixed is not None:
            return list(truth.fixed)
        fresh = content_seed(truth.seed, sample_seed) if truth.sample_share > 0 else None
        return observe(
            n,
            truth.index,
            truth.strength,
            truth.seed,
            truth.confuser,
            truth.bias,
            truth.overconfidence,
            sample_seed=fresh,
            sample_share=truth.sample_share,
        )

    # ---- kinds ---------------------------------------------------------------------

    def evidence(self, context: dict[str, Any]) -> tuple[View, Evidence]:
        """An answer-style context as this model sees it: the checked view and its evidence."""
        view = parse_view(context, self.params.min_pixels)
        return view, question_evidence(view, self.params)

    def _answer(self, context: dict[str, Any], options: tuple[str, ...]) -> Truth:
        view, ev = self.evidence(context)
        q, p = view.question, self.params
        if len(q["choices"]) != len(options):
            raise CommCPError(f"oracle answer query: {len(options)} options for {len(q['choices'])} choices")
        index = None if ev.value is None else choice_index(q["choices"], ev.value)
        if index is None or ev.quality <= 0:
            return Truth(None, "The view does not show the evidence for this question.")
        confuser = answer_confuser(q, index, ev.value or "")
        yes = q["qtype"] == "existence"
        return Truth(
            index,
            f"The view suggests: {ev.value} (option {options[index]}, quality {ev.quality:.2f}).",
            strength=p.vlm_signal * ev.quality,
            seed=content_seed("answer", q.get("qid"), q.get("text"), ev.instances),
            confuser=confuser,
            bias=p.existence_yes_bias if yes else p.vlm_confusion_bias,
            overconfidence=p.vlm_overconfidence,
        )

    def _view_relevance(self, context: dict[str, Any], options: tuple[str, ...]) -> Truth:
        _, ev = self.evidence(context)
        quality = ev.quality if ev.value is not None else 0.0
        yes = sigmoid((quality - self.params.relevance_mid) / self.params.relevance_width)
        index = _option(options, "Yes", "view_relevance")
        report = [1.0 - yes] * len(options)
        report[index] = yes
        return Truth(
            index if yes >= 0.5 else None, f"The view's evidence has quality {quality:.2f}.", fixed=tuple(report)
        )

    def _explore_worth(self, context: dict[str, Any], options: tuple[str, ...]) -> Truth:
        view = parse_view(context, self.params.min_pixels)
        targets = view.question["target_categories"]
        related = sorted(o["instance_id"] for o in view.visible if _related(o["category"], targets) in ("A", "B"))
        label = "Yes" if related else "No"
        names = sorted({o["category"] for o in view.visible if o["instance_id"] in related})
        return Truth(
            _option(options, label, "explore_worth"),
            f"Related objects in view: {', '.join(names) or 'none'}.",
            strength=self.params.vlm_signal,
            seed=content_seed("explore_worth", view.question.get("qid"), related),
            overconfidence=self.params.vlm_overconfidence,
        )

    def _direction(self, context: dict[str, Any], options: tuple[str, ...]) -> Truth:
        view = parse_view(context, self.params.min_pixels)
        points = field(context, "points", list, "direction")
        by_letter = {str(field(p, "letter", str, "point")).lower(): p for p in points}
        scores = []
        for option in options:
            point = by_letter.get(option.strip().lower())
            if point is None:
                raise CommCPError(f"oracle direction query: no point drawn for option {option!r}")
            scores.append(self._point_score(point, view))
        if max(scores) <= 0:
            return Truth(None, "No drawn direction shows anything related to the targets.")
        best = int(np.argmax(scores))
        marks = [
            (
                round(float(by_letter[o.strip().lower()].get("x", 0.0)), 1),
                round(float(by_letter[o.strip().lower()].get("y", 0.0)), 1),
            )
            for o in options
        ]
        return Truth(
            best,
            f"Direction {options[best]} leads toward the targets.",
            strength=self.params.vlm_signal,
            seed=content_seed("direction", view.question.get("qid"), marks, scores),
            overconfidence=self.params.vlm_overconfidence,
        )

    def _point_score(self, point: dict[str, Any], view: View) -> float:
        x, y = float(point.get("x", math.nan)), float(point.get("y", math.nan))
        targets = view.question["target_categories"]
        score = 0.0
        for obj in view.visible:
            pos = obj.get("position") or [math.inf, math.inf]
            if math.hypot(float(pos[0]) - x, float(pos[1]) - y) > self.params.direction_radius:
                continue
            rel = _related(obj["category"], targets)
            score += self.params.target_weight if rel == "A" else 1.0 if rel == "B" else 0.0
        return score

    def _object_relevance(self, context: dict[str, Any], options: tuple[str, ...]) -> Truth:
        observed = field(context, "observed", dict, "object_relevance")
        request = field(context, "request", dict, "object_relevance")
        category = field(observed, "category", str, "observed")
        targets = field(request, "target_categories", list, "request")
        if not targets:
            raise CommCPError("oracle object_relevance: request has no target categories")
        letter = _related(category, targets)
        target = next(t for t in targets if relation(category, t) == letter)
        p = self.params
        over = _option(options, "B", "object_relevance") if letter == "C" else None
        text = f"The observed {category} {RELATION_WORDS[letter]} the target {target}: {letter}."
        pair = (canonical_category(category), sorted(canonical_category(t) for t in targets))
        return Truth(
            _option(options, letter, "object_relevance"),
            text,
            strength=p.llm_signal,
            seed=content_seed("object_relevance", *pair),
            confuser=over,
            bias=p.llm_relevance_bias,
            overconfidence=p.llm_overconfidence,
            sample_share=p.llm_analysis_share if context.get("analysis") is True else 0.0,
        )


def _implied_options(context: dict[str, Any]) -> tuple[str, ...]:
    """The options a kind's choice query would carry (for ``generate``, which has none)."""
    kind = context.get("kind")
    if kind in ("view_relevance", "explore_worth"):
        return ("Yes", "No")
    if kind == "direction":
        points = field(context, "points", list, "direction")
        return tuple(str(p.get("letter", "")) if isinstance(p, dict) else "" for p in points)
    if kind == "answer":
        question = field(context, "question", dict, "answer")
        choices = field(question, "choices", list, "question")
        return tuple(chr(ord("A") + i) for i in range(len(choices)))
    return ("A", "B", "C", "D")
