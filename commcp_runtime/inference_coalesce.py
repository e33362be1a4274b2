"""Prompts asked in one event-loop turn, sent to the worker together (:class:`Coalescer`).

An agent step asks its independent prompts under ``asyncio.gather``: every prompt is queued
in the same turn of the loop, and at the end of that turn the queue goes out as a few
messages: one per distinct image, at most :data:`BATCH_CHUNK` prompts each; a group of one
goes as a plain query. Each caller still gets its own result or its own error, and a
cancelled caller simply drops out.
"""

from __future__ import annotations

import asyncio
from collections.abc import Awaitable, Callable
from dataclasses import dataclass
from typing import Generic, TypeVar

import numpy as np

from commcp_runtime.errors import CommCPError

BATCH_CHUNK = 64  # prompts per batch message

P = TypeVar("P")
T = TypeVar("T")


@dataclass
class Queued(Generic[P, T]):
    """A prompt waiting for the end of the event-loop turn."""

    prompt: P
    image: np.ndarray | None
    sim_time: float
    future: asyncio.Future[T]


class Coalescer(Generic[P, T]):
    """Queues prompts for one turn; ``one`` sends a lone prompt, ``many`` a batch of them
    (one result or one :class:`CommCPError` per prompt, in order)."""

    def __init__(
        self,
        one: Callable[[Queued[P, T]], Awaitable[T]],
        many: Callable[[list[Queued[P, T]]], Awaitable[list[T | CommCPError]]],
        chunk: int = BATCH_CHUNK,
    ) -> None:
        self._one, self._many, self._chunk = one, many, chunk
        self._queued: list[Queued[P, T]] = []
        self._flush_scheduled = False
        self._sending: set[asyncio.Task[None]] = set()

    async def ask(self, prompt: P, image: np.ndarray | None, sim_time: float) -> T:
        loop = asyncio.get_running_loop()
        future: asyncio.Future[T] = loop.create_future()
        self._queued.append(Queued(prompt, image, sim_time, future))
        if not self._flush_scheduled:
            self._flush_scheduled = True
            loop.call_soon(self._flush)
        return await future

    def _flush(self) -> None:
        """Send what this turn queued: one message per image, ``chunk`` prompts at most."""
        self._flush_scheduled = False
        queued = [q for q in self._queued if not q.future.done()]  # a cancelled caller drops out
        self._queued = []
        for group in by_image(queued):
            for start in range(0, len(group), self._chunk):
                task = asyncio.get_running_loop().create_task(self._send(group[start : start + self._chunk]))
                self._sending.add(task)
                task.add_done_callback(self._sending.discard)

    async def _send(self, group: list[Queued[P, T]]) -> None:
        results: list[T | CommCPError]
        try:
            results = [await self._one(group[0])] if len(group) == 1 else await self._many(group)
        except BaseException as exc:  # every waiting caller hears why
            for q in group:
                if not q.future.done():
                    q.future.set_exception(exc if isinstance(exc, Exception) else CommCPError("query cancelled"))
            if not isinstance(exc, Exception):
                raise
            return
        for q, result in zip(group, results, strict=True):
            if q.future.done():
                continue
            if isinstance(result, CommCPError):
                q.future.set_exception(result)
            else:
                q.future.set_result(result)


def by_image(queued: list[Queued[P, T]]) -> list[list[Queued[P, T]]]:
    """One group per distinct image (by identity); prompts without one join the first group."""
    groups: dict[int, list[Queued[P, T]]] = {}
    plain: list[Queued[P, T]] = []
    for q in queued:
        if q.image is None:
            plain.append(q)
        else:
            groups.setdefault(id(q.image), []).append(q)
    ordered = list(groups.values())
    if not ordered:
        return [plain] if plain else []
    ordered[0].extend(plain)
    return ordered
