"""CommCP's communication (paper §IV-A–C): relevance reasoning, calibrated messages, SV_com.

* :class:`RelevanceJudge` asks the LLM, for one observed object and one partner request,
  the paper's two-stage question (analysis, then one letter A–D) and keeps the option
  probabilities. Judgments depend on the object and the request, not on the view, so
  each (instance, request) pair is judged once per episode (``judge_once``).
  The worker returns the option probabilities at temperature 1 (a softmax over the option
  tokens); the judge tempers them to the LLM's temperature T (:func:`temper`, p^(1/T)
  renormalised), so calibration, the conformal filter and No-CP's choice see one set of
  numbers.
* :func:`select_objects` applies the message filter: conformal thresholds, the LLM's choice
  sampled from those probabilities (no-cp, :func:`sampled_option`) or random objects in the
  conformal filter's numbers of A and B (com-control). Every draw comes from the robot's
  :class:`~agents.seeds.Streams`, keyed by the object and the request (no-cp) or by the
  request and the step (com-control).
* :func:`message_value` is SV_com = log(tau1 * #relevant + tau2 * #target).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import partial

import numpy as np

from agents import prompts
from agents.conformal import Thresholds
from agents.methods import MessageFilter
from agents.seeds import Streams, derive_seed
from commcp_runtime.config.sections import AgentConfig
from commcp_runtime.inference import InferenceClient, chat
from commcp_runtime.schema import LETTERS, ObjectInfo, SeenObject
from commcp_runtime.schema.codec import to_json


@dataclass(frozen=True)
class PartnerRequest:
    owner: str
    qid: str
    question: str
    targets: tuple[str, ...]

    @property
    def target_text(self) -> str:
        return " or ".join(self.targets)


@dataclass(frozen=True)
class Judgment:
    probabilities: dict[str, float]

    @property
    def option(self) -> str:
        return max(LETTERS, key=lambda o: (self.probabilities.get(o, 0.0), -ord(o)))

    def p(self, option: str) -> float:
        return self.probabilities.get(option, 0.0)


def temper(probabilities: dict[str, float], temperature: float) -> dict[str, float]:
    """Option probabilities at ``temperature``: p_i^(1/T) / sum_j p_j^(1/T) (the softmax of
    the option logits divided by T). T = 1 leaves them as they are; all-zero stays zero."""
    if temperature <= 0:
        raise ValueError(f"temperature must be > 0, got {temperature}")
    if temperature == 1.0:
        return dict(probabilities)
    powered = {o: max(p, 0.0) ** (1.0 / temperature) for o, p in probabilities.items()}
    total = sum(powered.values())
    if total <= 0:
        return dict(probabilities)
    return {o: v / total for o, v in powered.items()}


def object_text(obj: ObjectInfo) -> str:
    """An observed object as the relevance prompts name it: its category (what a detector
    reports; its colour is a ground-truth attribute the LLM role is not given)."""
    return f"a {obj.category}"


class RelevanceJudge:
    """Two-stage LLM relevance reasoning with a per-episode cache."""

    def __init__(
        self,
        llm: InferenceClient,
        seed: int,
        skip_analysis: bool = False,
        judge_once: bool = True,
        analysis_tokens: int = 96,
        temperature: float = 0.7,
        prompt_order: str = "paper",
    ) -> None:
        self.llm, self.seed, self.prompt_order = llm, seed, prompt_order
        self.skip_analysis, self.judge_once = skip_analysis, judge_once
        self.analysis_tokens, self.temperature = analysis_tokens, temperature
        self._cache: dict[tuple[int, str], Judgment] = {}

    @classmethod
    def for_agent(cls, llm: InferenceClient, seed: int, agent: AgentConfig, judge_once: bool = True) -> RelevanceJudge:
        """A judge with the ``[agent]`` section's switches (analysis, judge once, temperature,
        prompt order); ``judge_once=False`` overrides the section (calibration judges every pair)."""
        return cls(
            llm,
            seed,
            agent.skip_analysis,
            agent.judge_once and judge_once,
            temperature=agent.llm_temperature,
            prompt_order=agent.relevance_prompt,
        )

    async def judge(self, obj: ObjectInfo, request: PartnerRequest, t: float) -> Judgment:
        key = (obj.instance_id, request.qid)
        if self.judge_once and key in self._cache:
            return self._cache[key]
        context = {
            "kind": "object_relevance",
            "observed": to_json(obj),
            "request": {"qid": request.qid, "target_categories": list(request.targets)},
        }
        observed, target = object_text(obj), request.target_text
        seed = derive_seed(self.seed, "relevance", obj.instance_id, request.qid)
        analysis = ""
        if not self.skip_analysis:
            gen = await self.llm.generate(
                chat(prompts.relevance_system(target), prompts.relevance_user(observed, target)),
                max_new_tokens=self.analysis_tokens,
                temperature=self.temperature,
                context=context,
                seed=seed,
                sim_time=t,
            )
            analysis = gen.text.strip()
        # The choice reads the analysis, sampled at the LLM's temperature with ``seed``: a
        # stand-in lets part of its belief change with that sample ("analysis").
        sampled = not self.skip_analysis and self.temperature > 0
        result = await self.llm.choice(
            chat(
                prompts.ONE_LETTER_SYSTEM, prompts.relevance_choice_user(observed, target, analysis, self.prompt_order)
            ),
            LETTERS,
            context={**context, "analysis": sampled},
            seed=seed,
            sim_time=t,
        )
        judgment = Judgment(temper(result.probabilities, self.temperature))
        self._cache[key] = judgment
        return judgment


@dataclass(frozen=True)
class Selection:
    relevant: tuple[ObjectInfo, ...]
    targets: tuple[ObjectInfo, ...]
    probabilities: dict[int, float]


def conformal_option(j: Judgment, th: Thresholds) -> str | None:
    """The prediction set among A and B; with both in it, the more probable (KnowNo)."""
    kept = [o for o in ("A", "B") if th.keeps(o, j.p(o))]
    return max(kept, key=j.p) if kept else None


def sampled_option(j: Judgment, rng: np.random.Generator) -> str:
    """The LLM's letter drawn from its (tempered) probabilities: one uniform, inverse CDF
    over A, B, C, D in that order (the uniform probabilities when all are zero)."""
    weights = [max(j.p(o), 0.0) for o in LETTERS]
    total = sum(weights)
    if total <= 0:
        weights, total = [1.0] * len(LETTERS), float(len(LETTERS))
    u = float(rng.random()) * total
    acc = 0.0
    for option, w in zip(LETTERS, weights, strict=True):
        acc += w
        if u < acc:
            return option
    return [o for o, w in zip(LETTERS, weights, strict=True) if w > 0][-1]  # u rounded up to the total


@dataclass(frozen=True)
class Draws:
    """Where one message's random draws come from: the robot's streams, the request, the step."""

    streams: Streams
    qid: str
    step: int

    def no_cp(self, obj: ObjectInfo) -> np.random.Generator:
        """No-CP's draw for one (robot, object, question): the same at every step."""
        return self.streams.rng("no-cp", obj.instance_id, self.qid)

    def com_control(self) -> np.random.Generator:
        return self.streams.rng("com-control", self.qid, self.step)


def filter_option(
    j: Judgment, filter_kind: MessageFilter, thresholds: Thresholds | None, rng: Callable[[], np.random.Generator]
) -> str | None:
    """The option (A or B) one judgment is kept as, or None: the conformal prediction set
    (``conformal`` and ``random``), or the LLM's choice sampled from the generator ``rng``
    gives (``none``; also ``conformal`` without thresholds)."""
    if filter_kind != "none" and thresholds is not None:
        return conformal_option(j, thresholds)
    option = sampled_option(j, rng())
    return option if option in ("A", "B") else None


Kept = tuple[ObjectInfo, str, float]  # object, option (A or B), its judged probability


def random_like(
    judged: Sequence[tuple[ObjectInfo, Judgment]], kept: Sequence[Kept], rng: np.random.Generator
) -> list[Kept]:
    """Com-Control: as many random objects as ``kept`` holds, with its A/B proportions.

    Draws ``len(kept)`` distinct objects uniformly from all of ``judged`` (one draw, none
    when nothing was kept); the first ``n_A`` drawn become possible targets (A), the rest
    relevant (B). Returned in ``judged`` order.
    """
    if not kept:
        return []
    n_a = sum(opt == "A" for _, opt, _ in kept)
    picks = [int(i) for i in rng.choice(len(judged), size=len(kept), replace=False)]
    labels = {i: "A" if k < n_a else "B" for k, i in enumerate(picks)}
    return [(judged[i][0], opt, judged[i][1].p(opt)) for i, opt in sorted(labels.items())]


def select_objects(
    judged: Sequence[tuple[ObjectInfo, Judgment]],
    filter_kind: MessageFilter,
    thresholds: Thresholds | None,
    draws: Draws,
) -> Selection:
    """Objects for one message: A = possible targets, B = relevant."""
    chosen: list[Kept] = []
    for obj, j in judged:
        option = filter_option(j, filter_kind, thresholds, partial(draws.no_cp, obj))
        if option is not None:
            chosen.append((obj, option, j.p(option)))
    if filter_kind == "random":
        chosen = random_like(judged, chosen, draws.com_control())
    return Selection(
        relevant=tuple(o for o, opt, _ in chosen if opt == "B"),
        targets=tuple(o for o, opt, _ in chosen if opt == "A"),
        probabilities={o.instance_id: p for o, _, p in chosen},
    )


def seen(obj: ObjectInfo, probability: float) -> SeenObject:
    return SeenObject(
        category=obj.category,
        colour=obj.colour,
        position=(obj.position[0], obj.position[1]),
        probability=round(probability, 6),
        instance_id=obj.instance_id,
    )


def message_position(objects: Sequence[ObjectInfo]) -> tuple[float, float]:
    xs = [o.position[0] for o in objects]
    ys = [o.position[1] for o in objects]
    return (round(float(np.mean(xs)), 2), round(float(np.mean(ys)), 2))


def message_value(n_relevant: int, n_target: int, tau1: float, tau2: float) -> float:
    """SV_com (paper eq. 3); 0 when the message carries nothing (log of 0 is never taken)."""
    total = tau1 * n_relevant + tau2 * n_target
    return math.log(total) if total > 0 else 0.0
