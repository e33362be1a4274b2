"""One robot's loop (docs/architecture.md, "The agent's step"): observe, map, perceive, check, communicate, value, move.

Every method of the paper is this loop with parts switched off (agents.methods).
"""

from __future__ import annotations

import asyncio
import logging
from collections import deque
from collections.abc import AsyncIterator
from dataclasses import dataclass
from typing import Any

from agents.communication import (
    Draws,
    Judgment,
    PartnerRequest,
    RelevanceJudge,
    message_position,
    message_value,
    seen,
    select_objects,
)
from agents.confidence import confident_letter
from agents.conformal import Thresholds
from agents.exploration import Decision, Explorer
from agents.methods import Method
from agents.perception import Perceiver
from agents.prompts import message_text
from agents.seeds import Streams
from agents.state import Accepted, Detections, QuestionBook
from agents.vision import View, VisionModel
from commcp_runtime.config import AgentConfig
from commcp_runtime.geometry import Pose2D
from commcp_runtime.schema import (
    AnswerRecord,
    CalibratedMessage,
    Envelope,
    EpisodeSpec,
    ObjectInfo,
    Observation,
    QuestionSpec,
    Request,
    SharedAnswer,
)

log = logging.getLogger("agent")

REPLAY_WINDOW = 8
"""Past views whose prompts are in flight at once while a restarted agent re-lives them."""


@dataclass
class Outgoing:
    """What a step publishes: charged messages / answers, and free requests."""

    charged: list[CalibratedMessage | SharedAnswer]
    free: list[Request]


class AgentBrain:
    """The decision part of an agent, free of the bus (so it can be tested in-process)."""

    def __init__(
        self,
        rid: str,
        spec: EpisodeSpec,
        cfg: AgentConfig,
        method: Method,
        vision: VisionModel,
        judge: RelevanceJudge | None,
        thresholds: Thresholds | None,
        streams: Streams,
        use_tsdf: bool | None = None,
        perceiver: Perceiver | None = None,
    ) -> None:
        """``use_tsdf`` overrides ``cfg.fuse_tsdf`` (tests); ``perceiver``: the VLM's perception
        (``agent.perception = "vlm"``), else the sim's semantic sensor (``obs.visible``);
        ``streams``: every random draw of the robot (frontier sampling, No-CP's choices,
        Com-Control's objects), keyed by (scene, seed, robot, step or object)."""
        self.rid, self.spec, self.cfg, self.method = rid, spec, cfg, method
        self.perceiver = perceiver
        self.vision, self.judge, self.thresholds, self.streams = vision, judge, thresholds, streams
        self.book = QuestionBook.from_episode(spec, rid)
        start = next(r.start for r in spec.robots if r.rid == rid)
        self.explorer = Explorer(
            spec.bounds,
            Pose2D(*start),
            spec.camera,
            streams,
            use_tsdf=cfg.fuse_tsdf if use_tsdf is None else use_tsdf,
            value_warmup_steps=cfg.value_warmup_steps,
            frontier_rule=method.frontier_rule,
        )
        self.sent_pairs: set[tuple[int, str]] = set()
        self.detections = Detections()
        self.messages_sent = 0  # calibrated messages published (charged)
        self.answers_shared = 0  # shared answers to partners' questions published (charged too)
        self.received_messages = 0

    # --- inputs -----------------------------------------------------------------------------

    def receive(self, publications: list[Envelope], t: float) -> None:
        for pub in publications:
            if isinstance(pub, Request):
                self.book.on_request(pub)
            elif isinstance(pub, CalibratedMessage) and pub.recipient == self.rid:
                self._on_message(pub)
            elif isinstance(pub, SharedAnswer) and pub.owner == self.rid:
                self._on_answer(pub, t)

    def _on_message(self, msg: CalibratedMessage) -> None:
        if not self.method.communicate or msg.qid in self.book.accepted:
            return
        value = message_value(len(msg.relevant), len(msg.possible_targets), self.cfg.tau1, self.cfg.tau2)
        self.explorer.values.write_com(msg.qid, msg.position, value)
        self.received_messages += 1
        log.info("%s <- %s: %s (SV_com %.2f at (%.1f, %.1f))", self.rid, msg.sender, msg.text, value, *msg.position)

    def _on_answer(self, ans: SharedAnswer, t: float) -> None:
        if not self.method.answer_sharing or ans.qid in self.book.accepted:
            return
        if ans.confidence > 1.0 - self.cfg.eps2:
            self.book.accept(ans.qid, Accepted(ans.letter, ans.sender, ans.confidence, False, t))
            log.info(
                "%s accepts %s's answer %s to %s (confidence %.2f)",
                self.rid,
                ans.sender,
                ans.letter,
                ans.qid,
                ans.confidence,
            )

    def initial_requests(self) -> list[Request]:
        if not self.method.communicate:
            return []
        return [self._request(q, withdrawn=False) for q in self.book.own()]

    def _request(self, q: QuestionSpec, withdrawn: bool) -> Request:
        return Request(
            run=self.spec.run,
            sender=self.rid,
            seq=0,
            sim_time=0.0,
            qid=q.qid,
            question=q.text,
            target_categories=q.target_categories,
            withdrawn=withdrawn,
        )

    # --- rejoining after a restart -----------------------------------------------------------

    def restore(self, answers: tuple[AnswerRecord, ...], own: list[Envelope], t: float) -> None:
        """Take back what a crashed predecessor had done, from what the sim recorded.

        ``answers``: the answers to own questions the sim committed (accepted, not to be
        committed again); ``own``: this robot's own past publications, giving the
        (object, request) pairs already sent (``new_objects_only``), the partner
        questions already answered and the message count. Partners' publications come
        back through the inbox; the maps, detections and answer trackers through
        :meth:`replay`.
        """
        for a in answers:
            self.book.accepted.setdefault(a.qid, Accepted(a.letter, a.answered_by, a.confidence, a.forced, t))
        for pub in own:
            if isinstance(pub, CalibratedMessage):
                self.sent_pairs.update((o.instance_id, pub.qid) for o in (*pub.relevant, *pub.possible_targets))
                self.messages_sent += 1
            elif isinstance(pub, SharedAnswer):
                self.book.shared.add(pub.qid)
                self.answers_shared += 1

    async def replay(self, views: AsyncIterator[Observation], window: int = REPLAY_WINDOW) -> int:
        """Re-live past observations (re-rendered by the sim at their poses) without acting.

        As in :meth:`think`: each frame goes into the maps, its objects into the
        detections; each still-open own question is asked again (answer and view
        relevance, for its tracker: the best letter so far at T_max) and, with semantic
        values, its value prompts are asked again and written into the value map. Open
        questions were open at every past step (an accepted answer stays), so with a
        model whose answers depend on the query alone (the oracle, any seeded model) this
        rebuilds the same maps and trackers. Partner questions, relevance judgments and
        the exploration state (turns in place, given-up frontiers) are not replayed.

        The views are re-lived in order, but the prompts of up to ``window`` views are in
        flight at once: a view's prompts are built (from the detections as they stood at
        that view) as soon as it arrives, and their replies are applied in view order, so
        the result equals re-living one view at a time, at a fraction of the latency.
        Returns the number of views re-lived.
        """
        inflight: deque[tuple[float, list[QuestionSpec], asyncio.Future[Any], asyncio.Future[Any] | None]] = deque()
        count = 0
        async for obs in views:
            inflight.append(await self._replay_prompts(obs))
            count += 1
            if len(inflight) >= window:
                await self._replay_apply(*inflight.popleft())
        try:
            while inflight:
                await self._replay_apply(*inflight.popleft())
        finally:
            for _t, _own, probes, values in inflight:
                probes.cancel()
                if values is not None:
                    values.cancel()
        return count

    async def _perceive(self, obs: Observation) -> list[ObjectInfo]:
        """The objects of a view: the sim's sensor list, or what the VLM reports (placed)."""
        if self.perceiver is None:
            return list(obs.visible)
        return await self.perceiver.perceive(obs, self.explorer.k, self.explorer.c2w(Pose2D(*obs.pose)))

    async def _replay_prompts(
        self, obs: Observation
    ) -> tuple[float, list[QuestionSpec], asyncio.Future[Any], asyncio.Future[Any] | None]:
        """A past view's local part (maps, perception, detections) now; its prompts sent, not awaited."""
        t, step = obs.sim_time, obs.step
        self.explorer.integrate(obs)
        visible = await self._perceive(obs)
        self.detections.add(visible)
        own = self.book.own_open()
        probes = asyncio.gather(*(self._probe(q, visible, obs, t, step) for q in own))
        values = self._value_prompts(own, visible, obs, t) if self.method.semantic_values else None
        return t, own, probes, values

    async def _replay_apply(
        self, t: float, own: list[QuestionSpec], probes: asyncio.Future[Any], values: asyncio.Future[Any] | None
    ) -> None:
        for q, (answer, rel) in zip(own, await probes, strict=True):
            self.book.tracker(q.qid).update(answer, rel, t)
        if values is not None:
            self._write_values(*await values)

    # --- one step -----------------------------------------------------------------------------

    async def think(self, obs: Observation) -> tuple[Decision, Outgoing]:
        """Everything between an observation and the next action.

        The step's independent prompts (answer and view relevance of every open question,
        relevance of every fresh object to every partner request) are asked concurrently,
        so the inference client sends them as one batch; their results are then applied in
        a fixed order, so the step does not depend on which reply comes first.
        """
        t, step = obs.sim_time, obs.step
        self.explorer.integrate(obs)
        visible = await self._perceive(obs)
        self.detections.add(visible)
        own = self.book.own_open()
        partners = self.book.partner_open() if self.method.answer_sharing else []
        requests = list(self.book.requests.values()) if self.method.communicate and self.judge else []
        checks, judged = await asyncio.gather(
            asyncio.gather(*(self._probe(q, visible, obs, t, step) for q in [*own, *partners])),
            asyncio.gather(*(self._judge_fresh(req, visible, t) for req in requests)),
        )
        charged: list[CalibratedMessage | SharedAnswer] = []
        self._accept_own(own, checks[: len(own)], t)
        charged += self._partner_answers(partners, checks[len(own) :], t)
        charged += [
            msg
            for req, js in zip(requests, judged, strict=True)
            if (msg := self._message_for(req, js, t, step)) is not None
        ]
        if self.method.semantic_values:
            await self._own_values(visible, obs, t, step)
        closed = [q for q in own if q.qid in self.book.accepted]
        free = [self._request(q, withdrawn=True) for q in closed] if self.method.communicate else []
        open_ids = [q.qid for q in self.book.own_open()]
        decision = self.explorer.decide(Pose2D(*obs.pose), step, open_ids, self.method.semantic_values)
        return decision, Outgoing(charged, free)

    def _probe(
        self, q: QuestionSpec, visible: list[ObjectInfo], obs: Observation, t: float, step: int
    ) -> asyncio.Future[tuple[dict[str, float], float]]:
        """The VLM's answer probabilities and view relevance for one question, asked now
        about the detections as they stand now."""
        view = View(visible, self.detections.for_question(q), int(obs.depth.shape[0] * obs.depth.shape[1]))
        return asyncio.gather(
            self.vision.answer(q, view, obs.rgb, t),
            self.vision.relevance(q, view, obs.rgb, t),
        )

    def _confident(self, q: QuestionSpec, probe: tuple[dict[str, float], float], t: float) -> tuple[str | None, float]:
        answer, rel = probe
        self.book.tracker(q.qid).update(answer, rel, t)
        letter = confident_letter(answer, rel, self.cfg.eps2)
        return letter, (answer[letter] * rel if letter else 0.0)

    def _accept_own(self, own: list[QuestionSpec], probes: list[tuple[dict[str, float], float]], t: float) -> None:
        for q, probe in zip(own, probes, strict=True):
            letter, score = self._confident(q, probe, t)
            if letter is not None:
                self.book.accept(q.qid, Accepted(letter, self.rid, score, False, t))
                log.info(
                    "%s answers %s '%s' -> %s (Ans x Rel %.2f > %.2f)",
                    self.rid,
                    q.qid,
                    q.text,
                    letter,
                    score,
                    1 - self.cfg.eps2,
                )

    def _partner_answers(
        self, partners: list[QuestionSpec], probes: list[tuple[dict[str, float], float]], t: float
    ) -> list[CalibratedMessage | SharedAnswer]:
        out: list[CalibratedMessage | SharedAnswer] = []
        for q, probe in zip(partners, probes, strict=True):
            letter, score = self._confident(q, probe, t)
            if letter is None:
                continue
            self.book.shared.add(q.qid)
            self.answers_shared += 1
            out.append(
                SharedAnswer(
                    run=self.spec.run,
                    sender=self.rid,
                    seq=0,
                    sim_time=t,
                    owner=q.owner,
                    qid=q.qid,
                    letter=letter,
                    confidence=min(1.0, score),
                    probabilities=(),
                    relevance=0.0,
                )
            )
            log.info("%s -> %s: answer %s to %s (confidence %.2f)", self.rid, q.owner, letter, q.qid, score)
        return out

    async def _judge_fresh(
        self, req: PartnerRequest, visible: list[ObjectInfo], t: float
    ) -> list[tuple[ObjectInfo, Judgment]]:
        """The LLM's relevance judgment of each object not yet sent for this request."""
        assert self.judge is not None
        fresh = [o for o in visible if not (self.cfg.new_objects_only and (o.instance_id, req.qid) in self.sent_pairs)]
        judgments = await asyncio.gather(*(self.judge.judge(o, req, t) for o in fresh))
        return list(zip(fresh, judgments, strict=True))

    def _message_for(
        self, req: PartnerRequest, judged: list[tuple[ObjectInfo, Judgment]], t: float, step: int
    ) -> CalibratedMessage | None:
        if not judged:
            return None
        draws = Draws(self.streams, req.qid, step)
        sel = select_objects(judged, self.method.message_filter, self.thresholds, draws)
        kept = [*sel.relevant, *sel.targets]
        if not kept:
            return None
        self.sent_pairs.update((o.instance_id, req.qid) for o in kept)
        position = message_position(kept)
        text = message_text(
            [o.category for o in sel.relevant], req.target_text, [o.category for o in sel.targets], position
        )
        self.messages_sent += 1
        log.info("%s -> %s: %s", self.rid, req.owner, text)
        return CalibratedMessage(
            run=self.spec.run,
            sender=self.rid,
            seq=0,
            sim_time=t,
            recipient=req.owner,
            qid=req.qid,
            target=req.target_text,
            relevant=tuple(seen(o, sel.probabilities[o.instance_id]) for o in sel.relevant),
            possible_targets=tuple(seen(o, sel.probabilities[o.instance_id]) for o in sel.targets),
            position=position,
            text=text,
            filter=self.method.message_filter,
        )

    async def _own_values(self, visible: list[ObjectInfo], obs: Observation, t: float, step: int) -> None:
        self._write_values(*await self._value_prompts(self.book.own_open(), visible, obs, t))

    def _value_prompts(
        self, own: list[QuestionSpec], visible: list[ObjectInfo], obs: Observation, t: float
    ) -> asyncio.Future[Any]:
        """The value prompts of one view, sent now; resolves to (questions, points, values)."""
        points = self.explorer.prompt_points(obs, self.cfg.max_prompt_points)

        async def ask() -> tuple[list[QuestionSpec], list[tuple[float, float]], list[list[float]]]:
            per_question = await asyncio.gather(
                *(self.vision.semantic_values(q, visible, obs.rgb, points, t) for q in own)
            )
            return own, points, list(per_question)

        return asyncio.ensure_future(ask())

    def _write_values(
        self, own: list[QuestionSpec], points: list[tuple[float, float]], per_question: list[list[float]]
    ) -> None:
        for q, values in zip(own, per_question, strict=True):
            for xy, v in zip(points, values, strict=True):
                self.explorer.values.write_own(q.qid, xy, v)
