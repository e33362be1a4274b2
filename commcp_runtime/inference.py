"""The agents' client for inference workers: ``await llm.choice(...)``, ``await llm.generate(...)``.

Replicas of a model announce themselves with liveliness tokens
(``commcp/alive/infer/<model>/<replica>``) and serve ``commcp/infer/<model>/<kind>/<replica>``.
The client sends each query to the live replica with the fewest queries in flight, and
retries on another replica after a timeout, an overload reply or a vanished replica; when
none is left it fails with a clear :class:`~commcp_runtime.errors.CommCPError`.

Choice and generate queries issued in the same event-loop turn (e.g. under
``asyncio.gather``) travel together (:mod:`commcp_runtime.inference_coalesce`): as one
:class:`~commcp_runtime.schema.ChoiceBatch` on ``choice-batch`` or one
:class:`~commcp_runtime.schema.GenerateBatch` on ``generate-batch`` (at most
:data:`~commcp_runtime.inference_coalesce.BATCH_CHUNK` prompts each, one image per batch);
a lone query goes as a plain ``ChoiceQuery`` / ``GenerateQuery``. Each prompt still gets
its own result or its own error.
"""

from __future__ import annotations

import asyncio
import itertools
import logging
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal, Protocol, TypeVar

import numpy as np

from commcp_runtime import keys
from commcp_runtime.bus import Bus, MembershipWatcher
from commcp_runtime.errors import BusError, BusTimeout, CommCPError, Overloaded
from commcp_runtime.inference_coalesce import Coalescer, Queued
from commcp_runtime.inference_results import ChoiceResult, GenerateResult
from commcp_runtime.schema import (
    ChatMessage,
    ChoiceBatch,
    ChoiceBatchReply,
    ChoicePrompt,
    ChoiceQuery,
    ChoiceReply,
    GenerateBatch,
    GenerateBatchReply,
    GeneratePrompt,
    GenerateQuery,
    GenerateReply,
)
from commcp_runtime.stats import Timings

log = logging.getLogger(__name__)


class _Reply(Protocol):
    @property
    def error(self) -> str: ...

    @property
    def error_kind(self) -> str: ...


R = TypeVar("R", bound=_Reply)


@dataclass(frozen=True)
class _Retry:
    """Why another replica should be asked: it vanished, timed out or is overloaded."""

    why: Literal["vanished", "timeout", "overloaded"]
    reason: str


@dataclass
class _AskState:
    """One query's progress over the replicas."""

    tried: list[str] = field(default_factory=list)
    asked: list[str] = field(default_factory=list)
    last_error: str = ""
    last_failure: _Retry | None = None
    failures: int = 0
    waiting_since: float | None = None
    delay: float = 0.05

    @property
    def overloaded(self) -> bool:
        """Whether the last replica asked answered that its queue is full."""
        return self.last_failure is not None and self.last_failure.why == "overloaded"


def chat(system: str | None, user: str) -> tuple[ChatMessage, ...]:
    """Chat messages for a system + user prompt."""
    turns = [ChatMessage(role="system", content=system)] if system else []
    return (*turns, ChatMessage(role="user", content=user))


class InferenceClient:
    """Queries one model's worker replicas over the bus."""

    def __init__(
        self,
        bus: Bus,
        model: str,
        run: str,
        sender: str,
        timeout: float = 120.0,
        attempts: int = 3,
        coalesce: bool = True,
        overload_wait_s: float = 30.0,
        replica_wait_s: float = 60.0,
    ) -> None:
        """``coalesce=False`` sends every query on its own; ``replica_wait_s``: how long
        a query waits for a live replica when none is left (one being restarted, say)."""
        self.bus, self.model, self.run, self.sender = bus, model, run, sender
        self.timeout, self.attempts, self.coalesce = timeout, attempts, coalesce
        self.overload_wait_s, self.replica_wait_s = overload_wait_s, replica_wait_s
        self._choices: Coalescer[ChoicePrompt, ChoiceResult] = Coalescer(self._choice_queued, self._choice_batch)
        self._generations: Coalescer[GeneratePrompt, GenerateResult] = Coalescer(
            self._generate_queued, self._generate_batch
        )
        self._seq = itertools.count()
        self._in_flight: dict[str, int] = {}
        self._watcher: MembershipWatcher = bus.watch_members(keys.alive_infer_all(model))
        self.queue = Timings()  # per prompt: time in the worker's queue before its batch ran
        self.round_trip = Timings()  # per query message: sent to reply (batches count once)

    async def wait_ready(self, timeout: float = 60.0) -> None:
        try:
            await self._watcher.wait_until(bool, timeout, what=f"an inference worker for {self.model!r}")
        except BusError:
            raise CommCPError(
                f"no inference worker serves model {self.model!r} after {timeout:.0f} s; start one with "
                f"`commcp worker --model {self.model} ...` (same --connect endpoint)"
            ) from None

    def replicas(self) -> list[str]:
        return sorted(keys.last_chunk(k) for k in self._watcher.members)

    async def choice(
        self,
        messages: tuple[ChatMessage, ...],
        options: tuple[str, ...],
        context: dict[str, Any] | None = None,
        image: np.ndarray | None = None,
        seed: int = 0,
        sim_time: float = 0.0,
    ) -> ChoiceResult:
        if not self.coalesce:
            return await self._choice_one(messages, options, context or {}, image, seed, sim_time)
        prompt = ChoicePrompt(
            messages=messages, options=options, context=context or {}, seed=seed, with_image=image is not None
        )  # validated here, in the caller
        return await self._choices.ask(prompt, image, sim_time)

    async def _choice_one(
        self,
        messages: tuple[ChatMessage, ...],
        options: tuple[str, ...],
        context: dict[str, Any],
        image: np.ndarray | None,
        seed: int,
        sim_time: float,
    ) -> ChoiceResult:
        query = ChoiceQuery(
            run=self.run,
            sender=self.sender,
            seq=next(self._seq),
            sim_time=sim_time,
            model=self.model,
            messages=messages,
            options=options,
            image=image,
            context=context,
            seed=seed,
        )
        reply = await self._ask("choice", query.to_bytes(), ChoiceReply.from_bytes)
        return ChoiceResult(
            dict(zip(reply.options, reply.probabilities, strict=True)),
            reply.model,
            reply.backend,
            reply.oracle,
            reply.compute_s,
            self._queued_for(reply.queue_s),
            reply.batch_size,
        )

    async def _choice_queued(self, q: Queued[ChoicePrompt, ChoiceResult]) -> ChoiceResult:
        p = q.prompt
        return await self._choice_one(p.messages, p.options, p.context, q.image, p.seed, q.sim_time)

    async def _choice_batch(self, group: list[Queued[ChoicePrompt, ChoiceResult]]) -> list[ChoiceResult | CommCPError]:
        batch = ChoiceBatch(**self._batch_fields(group))
        reply = await self._ask("choice-batch", batch.to_bytes(), ChoiceBatchReply.from_bytes)
        self._check_outcomes("choice-batch", len(reply.outcomes), len(group))
        results: list[ChoiceResult | CommCPError] = []
        for q, outcome in zip(group, reply.outcomes, strict=True):
            if outcome.error or len(outcome.probabilities) != len(q.prompt.options):
                reason = outcome.error or "one probability per option expected"
                results.append(CommCPError(f"choice on {self.model!r} (replica {reply.replica}): {reason}"))
            else:
                results.append(
                    ChoiceResult(
                        dict(zip(q.prompt.options, outcome.probabilities, strict=True)),
                        reply.model,
                        reply.backend,
                        reply.oracle,
                        reply.compute_s,
                        self._queued_for(reply.queue_s),
                        reply.batch_size,
                    )
                )
        return results

    async def generate(
        self,
        messages: tuple[ChatMessage, ...],
        max_new_tokens: int = 128,
        temperature: float = 0.0,
        context: dict[str, Any] | None = None,
        seed: int = 0,
        sim_time: float = 0.0,
        image: np.ndarray | None = None,
    ) -> GenerateResult:
        prompt = GeneratePrompt(
            messages=messages,
            max_new_tokens=max_new_tokens,
            temperature=temperature,
            context=context or {},
            seed=seed,
            with_image=image is not None,
        )  # validated here, in the caller
        if not self.coalesce:
            return await self._generate_one(prompt, image, sim_time)
        return await self._generations.ask(prompt, image, sim_time)

    async def _generate_queued(self, q: Queued[GeneratePrompt, GenerateResult]) -> GenerateResult:
        return await self._generate_one(q.prompt, q.image, q.sim_time)

    async def _generate_one(self, p: GeneratePrompt, image: np.ndarray | None, sim_time: float) -> GenerateResult:
        query = GenerateQuery(
            run=self.run,
            sender=self.sender,
            seq=next(self._seq),
            sim_time=sim_time,
            model=self.model,
            messages=p.messages,
            max_new_tokens=p.max_new_tokens,
            temperature=p.temperature,
            image=image,
            context=p.context,
            seed=p.seed,
        )
        reply = await self._ask("generate", query.to_bytes(), GenerateReply.from_bytes)
        return GenerateResult(reply.text, reply.model, reply.backend, reply.oracle, reply.compute_s)

    async def _generate_batch(
        self, group: list[Queued[GeneratePrompt, GenerateResult]]
    ) -> list[GenerateResult | CommCPError]:
        batch = GenerateBatch(**self._batch_fields(group))
        reply = await self._ask("generate-batch", batch.to_bytes(), GenerateBatchReply.from_bytes)
        self._check_outcomes("generate-batch", len(reply.outcomes), len(group))
        return [
            CommCPError(f"generate on {self.model!r} (replica {reply.replica}): {o.error}")
            if o.error
            else GenerateResult(o.text, reply.model, reply.backend, reply.oracle, reply.compute_s)
            for o in reply.outcomes
        ]

    def _batch_fields(self, group: list[Queued[Any, Any]]) -> dict[str, Any]:
        """A batch message's fields: the envelope, the prompts, the group's one image."""
        return {
            "run": self.run,
            "sender": self.sender,
            "seq": next(self._seq),
            "sim_time": max(q.sim_time for q in group),
            "model": self.model,
            "prompts": tuple(q.prompt for q in group),
            "image": next((q.image for q in group if q.image is not None), None),
        }

    def _check_outcomes(self, kind: str, got: int, asked: int) -> None:
        if got != asked:
            raise CommCPError(f"{kind} on {self.model!r}: {got} outcomes for {asked} prompts")

    def _queued_for(self, queue_s: float) -> float:
        self.queue.add(queue_s)
        return queue_s

    def figures(self) -> str:
        """One line of this client's inference figures (read by ``bench/bench_scale.py``)."""
        return f"queue {self.queue.summary_ms()}; round trip {self.round_trip.summary_ms()}"

    async def _ask(self, kind: str, payload: bytes, decode: Callable[[bytes], R]) -> R:
        """Ask the least busy replica; another one after a timeout or a vanished replica.

        A replica that vanishes while it holds the query (its process died: the query ends
        at once with no reply) does not use up ``attempts``; the query goes to another live
        replica. When no live replica is left, the client waits for one (backing off from
        50 ms to 1 s), for up to ``replica_wait_s`` in all — long enough for a supervisor to
        restart a worker. ``overload`` replies do not use up ``attempts`` either: when every
        live replica answered one, the client waits the same way, for up to
        ``overload_wait_s``, before it fails.
        """
        state = _AskState()
        loop = asyncio.get_running_loop()
        while state.failures < self.attempts:
            replica = self._pick(exclude=state.tried)
            if replica is None:
                if not await self._wait_for_replica(state, loop.time()):
                    break
                continue
            state.tried.append(replica)
            if replica not in state.asked:
                state.asked.append(replica)
            started = loop.time()
            reply = await self._ask_replica(kind, replica, payload, decode)
            if not isinstance(reply, _Retry):
                self.round_trip.add(loop.time() - started)
                return reply
            self._note_failure(state, replica, reply, loop.time() - started)
        raise self._ask_failed(kind, state)

    def _note_failure(self, state: _AskState, replica: str, failure: _Retry, elapsed: float) -> None:
        """Note a replica's failed answer: a replica that vanished before the timeout and an
        ``overloaded`` reply do not count against ``attempts``."""
        state.last_error, state.last_failure, error = failure.reason, failure, failure.reason
        if failure.why == "vanished" and elapsed < self.timeout:
            log.info("replica %s of %s went away during a query; asking another", replica, self.model)
            return
        if failure.why == "vanished":
            state.last_error = error = f"no reply within {self.timeout:.0f} s"
        if failure.why != "overloaded":
            state.failures += 1
            log.warning("replica %s of %s: %s; retrying elsewhere", replica, self.model, error)

    def _ask_failed(self, kind: str, state: _AskState) -> CommCPError:
        """Why a query got no answer: no live replica at all, or the last replica's error."""
        if not state.asked:
            return CommCPError(
                f"no live inference replica for model {self.model!r} within {self.replica_wait_s:.0f} s "
                f"(is a `commcp worker --model {self.model}` running on this bus?)"
            )
        failed = Overloaded if state.overloaded else CommCPError
        return failed(f"{kind} on {self.model!r} failed on replicas {', '.join(state.asked)}: {state.last_error}")

    async def _wait_for_replica(self, state: _AskState, now: float) -> bool:
        """Every live replica was tried: wait a little and try them all again (False: give up)."""
        overloaded = state.overloaded
        limit = self.overload_wait_s if overloaded else self.replica_wait_s
        if state.waiting_since is None:
            state.waiting_since = now
            if not overloaded:
                log.info("no live replica of %s answers; waiting up to %.0f s for one", self.model, limit)
        waited = now - state.waiting_since
        if waited >= limit:
            return False
        await asyncio.sleep(min(state.delay, limit - waited))
        state.delay, state.tried = min(2 * state.delay, 1.0), []
        return True

    async def _ask_replica(self, kind: str, replica: str, payload: bytes, decode: Callable[[bytes], R]) -> R | _Retry:
        """The reply, or why another replica should be tried; raises when the query itself failed."""
        key = keys.infer_replica(self.model, kind, replica)
        self._in_flight[replica] = self._in_flight.get(replica, 0) + 1
        try:
            replies = await self.bus.query(key, payload, timeout=self.timeout)
        finally:
            self._in_flight[replica] -= 1
        if not replies:
            return _Retry("vanished", "no reply (the replica went away)")
        if not replies[0].ok:
            failed = replies[0].failure(key)
            if isinstance(failed, BusTimeout):
                return _Retry("timeout", str(failed))
            raise CommCPError(f"{kind} on {self.model!r} (replica {replica}): {failed}")
        reply = decode(replies[0].payload)
        if reply.error_kind == "overloaded":
            return _Retry("overloaded", reply.error)
        if reply.error or reply.error_kind:
            raise CommCPError(f"{kind} on {self.model!r} (replica {replica}): {reply.error}")
        return reply

    def _pick(self, exclude: list[str]) -> str | None:
        live = [r for r in self.replicas() if r not in exclude]
        if not live:
            return None
        return min(live, key=lambda r: (self._in_flight.get(r, 0), r))
