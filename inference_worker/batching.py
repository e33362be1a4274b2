"""Asyncio dynamic batching in front of a synchronous batch function.

``submit(item)`` returns at once with a future; a single consumer task collects items
for up to ``window_s`` after the first one (or until ``max_batch_size``), runs the batch
function in a worker thread (``asyncio.to_thread``) so the event loop keeps serving
queries, and resolves each future with a :class:`Timed` result. While a batch computes,
new items queue up and form the next batch at once.

The queue is bounded (``max_pending``): when full, ``submit`` raises
:class:`OverloadError` immediately so callers can try another replica. If a batch
raises, its items are rerun one by one, so a bad item fails alone with its own error.
``max_batch_size=1`` turns batching off (for benchmarks).
"""

from __future__ import annotations

import asyncio
import contextlib
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Generic, TypeVar

from commcp_runtime.errors import CommCPError

I = TypeVar("I")  # noqa: E741
R = TypeVar("R")


class OverloadError(CommCPError):
    """The worker's queue is full; retry later or on another replica."""


@dataclass(frozen=True)
class Timed(Generic[R]):
    """A result with where its time went."""

    value: R
    queue_s: float  # from submit to the start of its batch
    compute_s: float  # the batch's compute time (shared by its items)
    batch_size: int


@dataclass
class _Pending(Generic[I, R]):
    item: I
    future: asyncio.Future[Timed[R]]
    submitted: float


class Batcher(Generic[I, R]):
    """Collects concurrent items into batches for ``run_batch`` (items in, results out)."""

    def __init__(
        self,
        run_batch: Callable[[list[I]], list[R]],
        *,
        max_batch_size: int = 8,
        window_s: float = 0.005,
        max_pending: int = 256,
    ) -> None:
        if max_batch_size < 1 or max_pending < 1 or window_s < 0:
            raise CommCPError("batcher: max_batch_size, max_pending >= 1 and window_s >= 0")
        self._run_batch = run_batch
        self.max_batch_size = max_batch_size
        self.window_s = window_s
        self._queue: asyncio.Queue[_Pending[I, R]] = asyncio.Queue(maxsize=max_pending)
        self._task: asyncio.Task[None] | None = None
        self._closed = False

    @property
    def pending(self) -> int:
        """Items queued and not yet taken into a batch."""
        return self._queue.qsize()

    def submit(self, item: I) -> asyncio.Future[Timed[R]]:
        """Queue ``item``; raises OverloadError at once when the queue is full."""
        if self._closed:
            raise CommCPError("batcher is closed")
        loop = asyncio.get_running_loop()
        future: asyncio.Future[Timed[R]] = loop.create_future()
        try:
            self._queue.put_nowait(_Pending(item, future, time.perf_counter()))
        except asyncio.QueueFull:
            raise OverloadError(f"inference queue full ({self._queue.maxsize} pending); try again later") from None
        if self._task is None:
            self._task = loop.create_task(self._consume(), name="batcher")
        return future

    def submit_many(self, items: list[I]) -> list[asyncio.Future[Timed[R]]]:
        """Queue all of ``items`` or none: OverloadError when they do not all fit."""
        free = self._queue.maxsize - self._queue.qsize()
        if len(items) > free:
            raise OverloadError(
                f"inference queue cannot take {len(items)} items ({self._queue.qsize()} of "
                f"{self._queue.maxsize} pending); try again later"
            )
        return [self.submit(item) for item in items]

    async def close(self) -> None:
        """Stop the consumer; queued items fail with CommCPError."""
        self._closed = True
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task
        while not self._queue.empty():
            entry = self._queue.get_nowait()
            if not entry.future.done():
                entry.future.set_exception(CommCPError("batcher closed before the item ran"))

    async def _consume(self) -> None:
        while True:
            batch = await self._collect()
            await self._run(batch)

    async def _collect(self) -> list[_Pending[I, R]]:
        batch = [await self._queue.get()]
        deadline = time.perf_counter() + self.window_s
        while len(batch) < self.max_batch_size:
            if not self._queue.empty():
                batch.append(self._queue.get_nowait())
                continue
            remaining = deadline - time.perf_counter()
            if remaining <= 0:
                break
            try:
                batch.append(await asyncio.wait_for(self._queue.get(), remaining))
            except TimeoutError:
                break
        return [entry for entry in batch if not entry.future.done()]  # drop cancelled

    async def _run(self, batch: list[_Pending[I, R]]) -> None:
        if not batch:
            return
        start = time.perf_counter()
        items = [entry.item for entry in batch]
        try:
            results = await asyncio.to_thread(self._checked_batch, items)
        except asyncio.CancelledError:
            _fail(batch, CommCPError("batcher closed while the item ran"))
            raise
        except Exception as exc:
            if len(batch) == 1:
                _fail(batch, exc)
            else:  # rerun singly, so that a bad item fails alone
                for entry in batch:
                    await self._run_single(entry, time.perf_counter())
            return
        compute = time.perf_counter() - start
        for entry, value in zip(batch, results, strict=True):
            _resolve(entry, Timed(value, start - entry.submitted, compute, len(batch)))

    async def _run_single(self, entry: _Pending[I, R], start: float) -> None:
        try:
            (value,) = await asyncio.to_thread(self._checked_batch, [entry.item])
        except asyncio.CancelledError:
            _fail([entry], CommCPError("batcher closed while the item ran"))
            raise
        except Exception as exc:
            _fail([entry], exc)
            return
        compute = time.perf_counter() - start
        _resolve(entry, Timed(value, start - entry.submitted, compute, 1))

    def _checked_batch(self, items: list[I]) -> list[R]:
        results = self._run_batch(items)
        if len(results) != len(items):
            raise CommCPError(f"backend returned {len(results)} results for {len(items)} items")
        return results


def _resolve(entry: _Pending[I, R], timed: Timed[R]) -> None:
    if not entry.future.done():
        entry.future.set_result(timed)


def _fail(entries: list[_Pending[I, R]], exc: BaseException) -> None:
    for entry in entries:
        if not entry.future.done():
            entry.future.set_exception(exc)
