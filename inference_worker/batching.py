"""Asyncio dynamic batching in front of a synchronous batch function.

``submit(item)`` returns at once with a future; a single consumer task collects items
for up to ``window_s`` after the first one (or until ``max_batch_size``), runs the batch
function in a worker thread (``asyncio.to_thread``) so the event loop keeps serving
queries, and resolves each future with a :class:`Timed` result. While a batch computes,
new items queue up and form the next batch at once.

Items carry their requester (``submit(item, requester)``; the worker passes the query's
run and sender) and queue per requester; batches are filled round-robin over the
requesters with items queued, one item each in turn, the turn kept from batch to batch.
A requester with one item queued therefore waits for at most one item of each other
requester before its own is taken, whatever their queues hold: it is in the next batch
formed when fewer than ``max_batch_size`` requesters are queued, and within
``ceil(R / max_batch_size)`` batches among R. With a single requester this is the plain
FIFO order.

The queue is bounded (``max_pending`` items in all, ``max_pending_each`` per requester,
by default the same): beyond either, ``submit`` raises :class:`OverloadError` immediately
so callers can try another replica or later, and one requester's flood cannot fill the
queue for the others when ``max_pending_each < max_pending``. If a batch raises, its
items are rerun one by one, so a bad item fails alone with its own error.
``max_batch_size=1`` turns batching off (for benchmarks).
"""

from __future__ import annotations

import asyncio
import contextlib
import time
from collections import deque
from collections.abc import Callable, Hashable
from dataclasses import dataclass
from typing import Generic, TypeVar

from commcp_runtime.errors import CommCPError, Overloaded

I = TypeVar("I")  # noqa: E741
R = TypeVar("R")


class OverloadError(Overloaded):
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
        max_pending_each: int | None = None,
    ) -> None:
        each = max_pending if max_pending_each is None else max_pending_each
        if max_batch_size < 1 or max_pending < 1 or each < 1 or window_s < 0:
            raise CommCPError("batcher: max_batch_size, max_pending, max_pending_each >= 1 and window_s >= 0")
        self._run_batch = run_batch
        self.max_batch_size = max_batch_size
        self.window_s = window_s
        self.max_pending, self.max_pending_each = max_pending, min(each, max_pending)
        self._queues: dict[Hashable, deque[_Pending[I, R]]] = {}  # requester -> its items, oldest first
        self._turn: deque[Hashable] = deque()  # requesters with items queued, next to serve first
        self._count = 0
        self.accepted = 0  # items queued in all (read by the worker's closing line)
        self._arrived = asyncio.Event()
        self._task: asyncio.Task[None] | None = None
        self._closed = False

    @property
    def pending(self) -> int:
        """Items queued and not yet taken into a batch."""
        return self._count

    def queued(self, requester: Hashable = "") -> int:
        """Items of ``requester`` queued and not yet taken into a batch."""
        return len(self._queues.get(requester, ()))

    def submit(self, item: I, requester: Hashable = "") -> asyncio.Future[Timed[R]]:
        """Queue ``item`` for ``requester``; raises OverloadError at once when the queue,
        or this requester's share of it, is full."""
        return self.submit_many([item], requester)[0]

    def submit_many(self, items: list[I], requester: Hashable = "") -> list[asyncio.Future[Timed[R]]]:
        """Queue all of ``items`` or none: OverloadError when they do not all fit."""
        if self._closed:
            raise CommCPError("batcher is closed")
        if self._count + len(items) > self.max_pending:
            what = "inference queue full" if len(items) == 1 else f"inference queue cannot take {len(items)} items"
            raise OverloadError(f"{what} ({self._count} of {self.max_pending} pending); try again later")
        own = self.queued(requester)
        if own + len(items) > self.max_pending_each:
            raise OverloadError(
                f"inference queue cannot take {len(items)} more items of {requester!r} ({own} of its "
                f"{self.max_pending_each} pending); try again later"
            )
        loop = asyncio.get_running_loop()
        queue = self._queues.get(requester)
        if queue is None:
            queue = self._queues[requester] = deque()
            self._turn.append(requester)  # a new requester is served after those already waiting
        futures: list[asyncio.Future[Timed[R]]] = []
        now = time.perf_counter()
        for item in items:
            future: asyncio.Future[Timed[R]] = loop.create_future()
            queue.append(_Pending(item, future, now))
            futures.append(future)
        self._count += len(items)
        self.accepted += len(items)
        self._arrived.set()
        if self._task is None:
            self._task = loop.create_task(self._consume(), name="batcher")
        return futures

    def _take(self) -> _Pending[I, R]:
        """The next item in round-robin order (one item per requester per turn)."""
        requester = self._turn.popleft()
        queue = self._queues[requester]
        entry = queue.popleft()
        self._count -= 1
        if queue:
            self._turn.append(requester)
        else:
            del self._queues[requester]
        return entry

    async def _wait_for_item(self, timeout: float | None) -> bool:
        """Wait until an item is queued (False: ``timeout`` passed first)."""
        while not self._count:
            self._arrived.clear()
            try:
                await asyncio.wait_for(self._arrived.wait(), timeout)
            except TimeoutError:
                return False
        return True

    async def close(self) -> None:
        """Stop the consumer; queued items fail with CommCPError."""
        self._closed = True
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task
        while self._count:
            entry = self._take()
            if not entry.future.done():
                entry.future.set_exception(CommCPError("batcher closed before the item ran"))

    async def _consume(self) -> None:
        while True:
            batch = await self._collect()
            await self._run(batch)

    async def _collect(self) -> list[_Pending[I, R]]:
        await self._wait_for_item(None)
        batch = [self._take()]
        deadline = time.perf_counter() + self.window_s
        while len(batch) < self.max_batch_size:
            if self._count:
                batch.append(self._take())
                continue
            remaining = deadline - time.perf_counter()
            if remaining <= 0 or not await self._wait_for_item(remaining):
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
