"""Probing the oracle backend's simulated VLM and LLM on realistic queries.

VLM answer role: views rendered by the sim host's own sensors (``sim_host.sensors``: the
renderer's instance ids, pixels per instance, the sim's minimum of 0.1 % of the image)
from random poses on the free cells of the navigation grid, and every question of the
scene asked about every view with the context the agents send (``kind`` "answer", the
question as an agent reads it, the view's objects, the image size) and the scene's answer
key, as the worker adds it (:mod:`inference_worker.answer_keys`). A query whose report is uniform (the
evidence is not in view, or the view supports a value that is none of the choices, such
as a partial count below the lowest choice) claims nothing; those are counted apart.

LLM relevance role: the calibration pairs (observed category, target category, true
option A-D), each asked as an ``object_relevance`` query the way the agents'
``RelevanceJudge`` does (the oracle ignores the prompt text and the analysis stage).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from agents.prompts import answer_prompt
from agents.vision import YES_NO
from commcp_apps.calibrate import pair_object
from commcp_runtime.geometry import Pose2D
from commcp_runtime.schema import LETTERS, GroundedQuestion, ObjectInfo
from commcp_runtime.schema.codec import to_json
from inference_worker.answer_keys import key_context
from inference_worker.backends.base import ChoiceItem
from inference_worker.backends.oracle import OracleBackend
from sim_host.benchmark.calibration import CalibrationPair
from sim_host.navigation import NavGrid
from sim_host.spec import scene_answer_key
from sim_host.world import Scene

Question = tuple[GroundedQuestion, str]


@dataclass(frozen=True)
class AnswerQuery:
    """One answer report that claims something (the evidence is in view)."""

    scene_id: str
    pose: int
    qid: str
    qtype: str
    quality: float  # the evidence quality the simulated VLM saw
    confidence: float  # the top probability
    top: str  # its letter
    answer: str  # the correct letter
    supported: str  # the letter the evidence in view supports (wrong for a partial count)
    instances: tuple[int, ...] = ()  # the evidence instances the report is about (its noise seed)
    relevance: float = 0.0  # the view-relevance report P(Yes) for the same view

    @property
    def correct(self) -> bool:
        return self.top == self.answer

    def committed(self, eps2: float) -> bool:
        """Whether an agent would accept the top letter here: Ans x Rel > 1 - eps2."""
        return self.confidence * self.relevance > 1.0 - eps2


@dataclass
class AnswerProbe:
    """The answer queries of one or more scenes, with the uniform ones counted by type."""

    queries: list[AnswerQuery] = field(default_factory=list)
    not_in_view: Counter[str] = field(default_factory=Counter)  # no evidence visible
    off_choices: Counter[str] = field(default_factory=Counter)  # a value none of the choices
    frames: int = 0
    asked: int = 0

    def extend(self, other: AnswerProbe) -> None:
        self.queries += other.queries
        self.not_in_view.update(other.not_in_view)
        self.off_choices.update(other.off_choices)
        self.frames += other.frames
        self.asked += other.asked


def free_poses(nav: NavGrid, rng: np.random.Generator, count: int) -> list[Pose2D]:
    """``count`` random poses (position and heading) on the free cells of the robots' grid."""
    return nav.sample_free_poses(rng, count, min_separation_m=0.5)


def answer_context(
    q: GroundedQuestion, visible: Sequence[ObjectInfo], image_pixels: int, key: dict[str, Any]
) -> dict[str, object]:
    """What an agent sends (the question as it reads it, the view), with the worker's answer key."""
    return {
        "kind": "answer",
        "question": to_json(q.public()),
        "visible": [to_json(o) for o in visible],
        "image_pixels": image_pixels,
        "answer_key": key,
    }


def answer_item(
    q: GroundedQuestion, visible: Sequence[ObjectInfo], image_pixels: int, key: dict[str, Any]
) -> ChoiceItem:
    return ChoiceItem(
        messages=(("user", answer_prompt(q, visible)),),
        options=q.letters,
        context=answer_context(q, visible, image_pixels, key),
    )


def relevance_item(answer: ChoiceItem) -> ChoiceItem:
    """The view-relevance query about the same view (does it suffice to answer?)."""
    return ChoiceItem(messages=answer.messages, options=YES_NO, context={**answer.context, "kind": "view_relevance"})


def probe_views(
    backend: OracleBackend,
    scene: Scene,
    questions: Sequence[Question],
    views: Sequence[Sequence[ObjectInfo]],
    image_pixels: int,
) -> AnswerProbe:
    """Every question asked about every view (one list of visible objects per view), with
    the view-relevance report of the kept queries."""
    probe, scene_id = AnswerProbe(frames=len(views)), scene.scene_id
    key = key_context(scene_answer_key("probe", scene))
    for pose, visible in enumerate(views):
        items = [answer_item(q, visible, image_pixels, key) for q, _ in questions]
        reports = backend.choice_batch(items)
        probe.asked += len(items)
        for (q, letter), item, report in zip(questions, items, reports, strict=True):
            truth = backend.truth(item.context, item.options)
            _, ev = backend.evidence(item.context)
            if truth.index is None:
                (probe.not_in_view if ev.value is None else probe.off_choices)[q.qtype] += 1
                continue
            top = int(np.argmax(report))
            relevance = backend.choice_batch([relevance_item(item)])[0][YES_NO.index("Yes")]
            probe.queries.append(
                AnswerQuery(
                    scene_id,
                    pose,
                    q.qid,
                    q.qtype,
                    ev.quality,
                    float(report[top]),
                    LETTERS[top],
                    letter,
                    LETTERS[truth.index],
                    ev.instances,
                    float(relevance),
                )
            )
    return probe


@dataclass(frozen=True)
class RelevanceQuery:
    """One object-relevance report against its pair's true option."""

    observed: str
    target: str
    label: str
    probabilities: tuple[float, ...]  # in LETTERS order

    @property
    def top(self) -> str:
        return LETTERS[int(np.argmax(self.probabilities))]

    @property
    def confidence(self) -> float:
        return max(self.probabilities)

    @property
    def correct(self) -> bool:
        return self.top == self.label

    def p(self, option: str) -> float:
        return self.probabilities[LETTERS.index(option)]


def relevance_context(obj: ObjectInfo, qid: str, target: str) -> dict[str, object]:
    return {
        "kind": "object_relevance",
        "observed": to_json(obj),
        "request": {"qid": qid, "target_categories": [target]},
    }


def probe_relevance(backend: OracleBackend, pairs: Sequence[CalibrationPair]) -> list[RelevanceQuery]:
    """Each calibration pair asked as the agents ask it (observed object, partner's target)."""
    items = [
        ChoiceItem(
            messages=(("user", f"a {p.observed_category} / {p.target_category}"),),
            options=LETTERS,
            context=relevance_context(pair_object(i, p), f"cal{i}", p.target_category),
        )
        for i, p in enumerate(pairs)
    ]
    reports = backend.choice_batch(items)
    return [
        RelevanceQuery(p.observed_category, p.target_category, p.option, tuple(float(x) for x in r))
        for p, r in zip(pairs, reports, strict=True)
    ]


def confusion(queries: Sequence[RelevanceQuery]) -> dict[str, dict[str, int]]:
    """Counts per (true option, argmax option)."""
    table = {t: dict.fromkeys(LETTERS, 0) for t in LETTERS}
    for q in queries:
        table[q.label][q.top] += 1
    return table


def mean_true_probability(queries: Sequence[RelevanceQuery], option: str) -> float:
    """Mean probability given to the true option over the pairs whose true option is ``option``."""
    values = [q.p(option) for q in queries if q.label == option]
    return float(np.mean(values)) if values else float("nan")
