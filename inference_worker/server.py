"""The inference worker process: one model replica served over the bus.

Queryables (docs/architecture.md, "Key expressions"):
``commcp/infer/<model>/{choice,choice-batch,generate,generate-batch}/<replica>``
(the per-replica keys the agents' client uses) and the same keys without ``/<replica>``;
liveliness token ``commcp/alive/infer/<model>/<replica>``, declared once the model is
loaded. Each query is decoded (schema-validated), turned into a backend item and sent
through a :class:`~inference_worker.batching.Batcher`, queued under its requester (the
query's run and sender) and served round-robin over the requesters, so one robot's flood
delays another's prompt by at most one prompt of each other requester; the reply carries
the timing and batch size. A full queue answers with ``error_kind`` "overloaded" so the client
retries another replica; a bad query (e.g. a multi-token option) fails alone with its
reason in ``error``. A :class:`~commcp_runtime.schema.ChoiceBatch` (``choice-batch``) puts
all its prompts into the batcher at once and answers them in one reply; a bad prompt fails
in its own outcome; a :class:`~commcp_runtime.schema.GenerateBatch` (``generate-batch``)
likewise for generation. A stand-in backend that plays its model with the scene's truth
(``answer_key_kinds``) gets each run's answer key from the sim host
(:mod:`inference_worker.answer_keys`), added to the context of the queries of those kinds;
a query whose key cannot be had fails with the reason in ``error``.
"""

from __future__ import annotations

import argparse
import asyncio
import dataclasses
import itertools
import logging
import os
import re
import socket
from collections.abc import Callable
from typing import Any

import numpy as np

from commcp_runtime import keys
from commcp_runtime.bus import Bus, BusConfig
from commcp_runtime.config.variants import ModelConfig
from commcp_runtime.errors import CommCPError, Overloaded
from commcp_runtime.process import run_async
from commcp_runtime.schema import (
    ChoiceBatch,
    ChoiceBatchReply,
    ChoiceOutcome,
    ChoicePrompt,
    ChoiceQuery,
    ChoiceReply,
    GenerateBatch,
    GenerateBatchReply,
    GenerateOutcome,
    GeneratePrompt,
    GenerateQuery,
    GenerateReply,
)
from inference_worker.answer_keys import AnswerKeys
from inference_worker.backends.base import Backend, ChoiceItem, GenerateItem, create_backend
from inference_worker.batching import Batcher, Timed
from inference_worker.cli import WorkerOptions

log = logging.getLogger(__name__)
Requester = tuple[str, str]  # (run, sender) of a query: the batcher's round-robin unit


@dataclasses.dataclass(frozen=True)
class Failed:
    """A query, or one prompt of a batch, that failed, with its reason; ``overloaded``: the
    queue was full (the reply's ``error_kind`` tells the client to ask another replica)."""

    reason: str
    overloaded: bool = False

    @property
    def kind(self) -> str:
        return "overloaded" if self.overloaded else "failed"


def default_replica_id() -> str:
    """``<host>-<pid>``, cleaned into a key chunk."""
    host = re.sub(r"[^A-Za-z0-9_.-]", "-", socket.gethostname()).strip("-.") or "host"
    return f"{host}-{os.getpid()}"


class WorkerServer:
    """Serves one backend's choice and generate queries, batched."""

    def __init__(
        self,
        bus: Bus,
        backend: Backend,
        model: str,
        replica: str,
        *,
        max_batch_size: int = 16,
        window_s: float = 0.005,
        max_pending: int = 256,
        max_pending_each: int | None = None,
        backend_label: str = "",
    ) -> None:
        """``max_pending_each``: one requester's (run and sender's) share of the queue,
        by default half of ``max_pending`` (so a flood from one robot never fills it)."""
        self.bus, self.backend, self.model = bus, backend, model
        self.backend_label = (backend_label or backend.name)[:64]
        self.replica = keys.check_chunk(replica, "replica id")
        batching: dict[str, Any] = {
            "max_batch_size": max_batch_size,
            "window_s": window_s,
            "max_pending": max_pending,
            "max_pending_each": max(1, max_pending // 2) if max_pending_each is None else max_pending_each,
        }
        self.choices: Batcher[ChoiceItem, list[float]] = Batcher(backend.choice_batch, **batching)
        self.generations: Batcher[GenerateItem, str] = Batcher(backend.generate_batch, **batching)
        self._seq = itertools.count()
        self.key_kinds: frozenset[str] = frozenset(getattr(backend, "answer_key_kinds", ()))
        self.answer_keys = AnswerKeys(bus) if self.key_kinds else None

    def serve(self) -> None:
        """Declare the queryables, then the liveliness token."""
        handlers = (
            ("choice", self.on_choice),
            ("choice-batch", self.on_choice_batch),
            ("generate", self.on_generate),
            ("generate-batch", self.on_generate_batch),
        )
        for kind, handler in handlers:
            self.bus.queryable(keys.infer_replica(self.model, kind, self.replica), handler)
            self.bus.queryable(keys.infer(self.model, kind), handler)
        self.bus.declare_token(keys.alive_infer(self.model, self.replica))
        log.info(
            "serving %s (backend %s%s) as replica %s",
            self.model,
            self.backend.name,
            ", oracle" if self.backend.is_oracle else "",
            self.replica,
        )

    async def close(self) -> None:
        await self.choices.close()
        await self.generations.close()
        # One line, read by bench/bench_step_cost.py (prompts per robot step).
        log.info("served %d choice and %d generation prompts", self.choices.accepted, self.generations.accepted)

    async def _keyed(self, run: str, context: dict[str, Any]) -> dict[str, Any]:
        """``context`` with the run's answer key, for a backend that wants it (a stand-in)."""
        if self.answer_keys is None or context.get("kind") not in self.key_kinds:
            return context
        key = await self.answer_keys.context(run, str(context.get("scene_id", "")))
        return {**context, "answer_key": key}

    async def on_choice(self, _key: str, payload: bytes) -> bytes:
        query = ChoiceQuery.from_bytes(payload)
        try:
            item = _choice_item(query, query.image, await self._keyed(query.run, dict(query.context)))
            timed, failed = await self._run(self.choices, item, query.model, (query.run, query.sender))
        except CommCPError as exc:
            timed, failed = None, Failed(str(exc)[:2000])
        reply = ChoiceReply(
            **self._envelope(query.run, query.sim_time, query.model, timed, failed),
            options=tuple(query.options),
            probabilities=tuple(timed.value) if timed else (),
        )
        return reply.to_bytes()

    async def on_choice_batch(self, _key: str, payload: bytes) -> bytes:
        batch = ChoiceBatch.from_bytes(payload)
        try:
            items = await self._batch_items(batch, _choice_item)
            timed, results, failed = await self._run_many(self.choices, items, batch.model, (batch.run, batch.sender))
        except CommCPError as exc:
            timed, results, failed = None, [], Failed(str(exc)[:2000])
        outcomes = tuple(
            ChoiceOutcome(probabilities=(), error=r.reason)
            if isinstance(r, Failed)
            else ChoiceOutcome(probabilities=tuple(r), error="")
            for r in results
        )
        reply = ChoiceBatchReply(
            **self._envelope(batch.run, batch.sim_time, batch.model, timed, failed),
            outcomes=outcomes,
        )
        return reply.to_bytes()

    async def on_generate_batch(self, _key: str, payload: bytes) -> bytes:
        batch = GenerateBatch.from_bytes(payload)
        try:
            items = await self._batch_items(batch, _generate_item)
            timed, results, failed = await self._run_many(
                self.generations, items, batch.model, (batch.run, batch.sender)
            )
        except CommCPError as exc:
            timed, results, failed = None, [], Failed(str(exc)[:2000])
        outcomes = tuple(
            GenerateOutcome(text="", error=r.reason) if isinstance(r, Failed) else GenerateOutcome(text=r, error="")
            for r in results
        )
        reply = GenerateBatchReply(
            **self._envelope(batch.run, batch.sim_time, batch.model, timed, failed),
            outcomes=outcomes,
        )
        return reply.to_bytes()

    async def _batch_items(self, batch: ChoiceBatch | GenerateBatch, make: Callable[..., Any]) -> list[Any]:
        """The backend's item for each prompt of ``batch``: its context keyed, the batch's
        image attached where the prompt asks for it."""
        prompts: tuple[ChoicePrompt | GeneratePrompt, ...] = batch.prompts
        contexts = [await self._keyed(batch.run, dict(p.context)) for p in prompts]
        return [make(p, batch.image if p.with_image else None, c) for p, c in zip(prompts, contexts, strict=True)]

    async def _run_many(
        self, batcher: Batcher[Any, Any], items: list[Any], model: str, requester: Requester
    ) -> tuple[Timed[Any] | None, list[Any], Failed | None]:
        """(the slowest prompt's timing, each prompt's value or :class:`Failed`, None) or (None, [], why)."""
        if wrong := self._wrong_model(model):
            return None, [], Failed(wrong)
        try:
            futures = batcher.submit_many(items, requester)
        except Overloaded as exc:
            return None, [], Failed(f"overload: {exc}", overloaded=True)
        results = await asyncio.gather(*futures, return_exceptions=True)
        values: list[Any] = []
        timings: list[Timed[Any]] = []
        for result in results:
            if isinstance(result, Timed):
                timings.append(result)
                values.append(result.value)
            elif isinstance(result, CommCPError):
                values.append(Failed(str(result)[:2000]))
            else:
                raise result
        slowest = max(timings, key=lambda t: t.queue_s + t.compute_s, default=None)
        return slowest, values, None

    async def on_generate(self, _key: str, payload: bytes) -> bytes:
        query = GenerateQuery.from_bytes(payload)
        failed: Failed | None = None
        try:
            context = await self._keyed(query.run, dict(query.context))
        except CommCPError as exc:
            context, failed = {}, Failed(str(exc)[:2000])
        item = _generate_item(query, query.image, context)
        timed: Timed[Any] | None = None
        if failed is None:
            timed, failed = await self._run(self.generations, item, query.model, (query.run, query.sender))
        reply = GenerateReply(
            **self._envelope(query.run, query.sim_time, query.model, timed, failed),
            text=timed.value if timed else "",
        )
        return reply.to_bytes()

    async def _run(
        self, batcher: Batcher[Any, Any], item: Any, model: str, requester: Requester
    ) -> tuple[Timed[Any] | None, Failed | None]:
        """(result, None) or (None, why) — the reason goes back in the reply's ``error``."""
        if wrong := self._wrong_model(model):
            return None, Failed(wrong)
        try:
            return await batcher.submit(item, requester), None
        except Overloaded as exc:
            return None, Failed(f"overload: {exc}", overloaded=True)
        except CommCPError as exc:
            return None, Failed(str(exc)[:2000])

    def _wrong_model(self, model: str) -> str:
        """Why this replica cannot serve ``model`` ("" when it can)."""
        if keys.model_chunk(model) != keys.model_chunk(self.model):
            return f"this replica serves {self.model!r}, not {model!r}"
        return ""

    def _envelope(
        self, run: str, sim_time: float, model: str, timed: Timed[Any] | None, failed: Failed | None
    ) -> dict[str, Any]:
        return {
            "run": run,
            "sender": self.replica,
            "seq": next(self._seq),
            "sim_time": sim_time,
            "model": model,
            "backend": self.backend_label,
            "oracle": self.backend.is_oracle,
            "error": failed.reason if failed else "",
            "error_kind": failed.kind if failed else "",
            "queue_s": timed.queue_s if timed else 0.0,
            "compute_s": timed.compute_s if timed else 0.0,
            "batch_size": timed.batch_size if timed else 0,
            "replica": self.replica,
        }


def _choice_item(prompt: ChoiceQuery | ChoicePrompt, image: np.ndarray | None, context: dict[str, Any]) -> ChoiceItem:
    """The backend's item for one choice prompt (a whole query, or one prompt of a batch)."""
    return ChoiceItem(
        messages=tuple((m.role, m.content) for m in prompt.messages),
        options=tuple(prompt.options),
        image=image,
        context=context,
        seed=prompt.seed,
    )


def _generate_item(
    prompt: GenerateQuery | GeneratePrompt, image: np.ndarray | None, context: dict[str, Any]
) -> GenerateItem:
    """The backend's item for one generation prompt (a whole query, or one prompt of a batch)."""
    return GenerateItem(
        messages=tuple((m.role, m.content) for m in prompt.messages),
        max_new_tokens=prompt.max_new_tokens,
        temperature=prompt.temperature,
        image=image,
        context=context,
        seed=prompt.seed,
    )


async def serve_worker(model: ModelConfig, options: WorkerOptions, bus_config: BusConfig) -> int:
    """Load ``model``'s backend (its registered kind's options), join the bus, serve until cancelled."""
    backend = await asyncio.to_thread(create_backend, model.backend, **model.backend_options())
    if not backend.is_oracle:  # the first forward pass is slow; pay it before joining
        warm = ChoiceItem(messages=(("user", "Answer A or B."),), options=("A", "B"))
        await asyncio.to_thread(backend.choice_batch, [warm])
    async with await Bus.open(bus_config) as bus:
        server = WorkerServer(
            bus,
            backend,
            model.name,
            options.replica or default_replica_id(),
            max_batch_size=options.max_batch,
            window_s=options.batch_window_ms / 1000.0,
            max_pending=options.max_pending,
            max_pending_each=options.max_pending_each or None,
            backend_label=model.backend,
        )
        server.serve()
        try:
            await asyncio.Event().wait()
        finally:
            await server.close()
    return 0


def main(args: argparse.Namespace, overrides: list[str]) -> int:
    """``commcp worker`` entry point: serves the run configuration's ``models.<role>``."""
    from commcp_runtime.command import config_from_args

    cfg = config_from_args(args, overrides)
    model, options = cfg.models.role(args.role), WorkerOptions.from_args(args)
    return run_async(lambda: serve_worker(model, options, worker_bus_config(cfg.bus)))


def worker_bus_config(section: BusConfig) -> BusConfig:
    """The worker's session: shared memory off, so it maps no segment of its clients.

    A worker outlives the episodes it serves; with Zenoh's shared-memory transport on, every
    agent that sends it an image leaves its 16 MiB pool and its metadata segment mapped in
    the worker for good (about 17 MB of RSS and 2 descriptors per agent). Over the socket an
    image costs one copy, well under a millisecond.
    """
    return dataclasses.replace(section, shared_memory=False)
