"""The VLM role (EUC's prompts): answer probabilities, view relevance and semantic values.

Every query carries a structured ``context`` (the question, the objects of the view and
the robot's detections so far) so that the oracle backend can simulate a VLM; real
backends read only the prompt (and the image when ``send_image`` is set for an
image-text model). The prompts carry only what a robot could know: detected categories
and their positions, never colours, states or rooms.

A query's seed depends on the question and the prompt kind only, not on the step: a
model that samples would sample alike for the same view, and the oracle ignores it.
"""

from __future__ import annotations

import asyncio
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from agents import prompts
from agents.seeds import derive_seed
from commcp_runtime.inference import InferenceClient, chat
from commcp_runtime.schema import LETTERS, ObjectInfo, QuestionSpec
from commcp_runtime.schema.codec import to_json

YES_NO = ("Yes", "No")


@dataclass(frozen=True)
class View:
    """What one question's VLM prompts are about: this view's objects, the robot's best
    sighting so far of the question's evidence and target objects, the image size."""

    visible: Sequence[ObjectInfo]
    seen: Sequence[ObjectInfo] = ()
    image_pixels: int = 320 * 240


class VisionModel:
    """The VLM's prompts; ``scene_id`` (the episode spec's) names the scene in every context."""

    def __init__(self, client: InferenceClient, seed: int, send_image: bool = False, scene_id: str = "") -> None:
        self.client, self.seed, self.send_image, self.scene_id = client, seed, send_image, scene_id

    def _context(self, kind: str, q: QuestionSpec, visible: Sequence[ObjectInfo], **extra: Any) -> dict[str, Any]:
        context = {"kind": kind, "question": to_json(q), "visible": [to_json(o) for o in visible], **extra}
        return {**context, "scene_id": self.scene_id} if self.scene_id else context

    def _answer_context(self, kind: str, q: QuestionSpec, view: View) -> dict[str, Any]:
        return self._context(
            kind, q, view.visible, seen=[to_json(o) for o in view.seen], image_pixels=view.image_pixels
        )

    async def _choice(
        self,
        user: str,
        options: tuple[str, ...],
        context: dict[str, Any],
        image: np.ndarray | None,
        t: float,
        *tag: object,
    ) -> dict[str, float]:
        result = await self.client.choice(
            chat(None, user),
            options,
            context=context,
            image=image if self.send_image else None,
            seed=derive_seed(self.seed, context["kind"], *tag),
            sim_time=t,
        )
        return result.probabilities

    async def perceive(self, image: np.ndarray, t: float, max_new_tokens: int) -> str:
        """The VLM's PERCEIVE answer on a frame (greedy, so a frame gives one answer); the image
        goes whatever ``send_image`` says: perception needs it."""
        reply = await self.client.generate(
            chat(None, prompts.PERCEIVE),
            max_new_tokens=max_new_tokens,
            temperature=0.0,
            context={"kind": "perceive"},
            seed=derive_seed(self.seed, "perceive"),
            sim_time=t,
            image=image,
        )
        return reply.text

    async def answer(self, q: QuestionSpec, view: View, image: np.ndarray | None, t: float) -> dict[str, float]:
        letters = tuple(LETTERS[: len(q.choices)])
        return await self._choice(
            prompts.answer_prompt(q, view.visible), letters, self._answer_context("answer", q, view), image, t, q.qid
        )

    async def relevance(self, q: QuestionSpec, view: View, image: np.ndarray | None, t: float) -> float:
        probs = await self._choice(
            prompts.view_relevance_prompt(q, view.visible),
            YES_NO,
            self._answer_context("view_relevance", q, view),
            image,
            t,
            q.qid,
        )
        return probs["Yes"]

    async def semantic_values(
        self,
        q: QuestionSpec,
        visible: Sequence[ObjectInfo],
        image: np.ndarray | None,
        points: list[tuple[float, float]],
        t: float,
    ) -> list[float]:
        """EUC's value per prompt point: local (direction softmax x n/3) x global exp(P(Yes)/0.5)/3."""
        if not points:
            return []
        worth_query = self._choice(
            prompts.explore_worth_prompt(q, visible),
            YES_NO,
            self._context("explore_worth", q, visible),
            image,
            t,
            q.qid,
        )
        if len(points) == 1:
            return [math.exp((await worth_query)["Yes"] / 0.5) / 3.0]
        letters = tuple(LETTERS[: len(points)])
        marks = [{"letter": letter, "x": x, "y": y} for letter, (x, y) in zip(letters, points, strict=True)]
        worth, local = await asyncio.gather(
            worth_query,
            self._choice(
                prompts.direction_prompt(q, visible, letters),
                letters,
                self._context("direction", q, visible, points=marks),
                image,
                t,
                q.qid,
            ),
        )
        global_value = math.exp(worth["Yes"] / 0.5) / 3.0
        n = len(points)
        return [local[letter] * n / 3.0 * global_value for letter in letters]
