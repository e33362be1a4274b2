"""The asyncio dynamic batcher."""

from __future__ import annotations

import asyncio
import threading
import time

import pytest

from commcp_runtime.errors import CommCPError
from inference_worker.batching import Batcher, OverloadError, Timed


class Recorder:
    """A batch function that squares ints, refuses negatives, and records batch sizes."""

    def __init__(self, delay_s: float = 0.0) -> None:
        self.sizes: list[int] = []
        self.delay_s = delay_s
        self.threads: set[int] = set()

    def __call__(self, items: list[int]) -> list[int]:
        self.sizes.append(len(items))
        self.threads.add(threading.get_ident())
        time.sleep(self.delay_s)
        if any(i < 0 for i in items):
            raise CommCPError(f"negative item in {items}")
        return [i * i for i in items]


def test_concurrent_items_form_batches() -> None:
    async def main() -> list[int]:
        batcher = Batcher(run, max_batch_size=4, window_s=0.02)
        results = await asyncio.gather(*(batcher.submit(i) for i in range(10)))
        await batcher.close()
        assert max(r.batch_size for r in results) > 1
        assert all(r.queue_s >= 0 and r.compute_s >= 0 for r in results)
        return [r.value for r in results]

    run = Recorder(delay_s=0.01)
    assert asyncio.run(main()) == [i * i for i in range(10)]
    assert max(run.sizes) == 4 and sum(run.sizes) == 10
    assert threading.get_ident() not in run.threads  # computed off the event loop


def test_batching_off_runs_items_singly() -> None:
    async def main() -> None:
        batcher = Batcher(run, max_batch_size=1)
        await asyncio.gather(*(batcher.submit(i) for i in range(5)))
        await batcher.close()

    run = Recorder()
    asyncio.run(main())
    assert run.sizes == [1] * 5


def test_full_queue_raises_overload_at_once() -> None:
    async def main() -> None:
        batcher = Batcher(Recorder(delay_s=0.05), max_batch_size=1, max_pending=2)
        first = [batcher.submit(i) for i in range(2)]
        with pytest.raises(OverloadError, match="queue full"):
            batcher.submit(99)
        assert [r.value for r in await asyncio.gather(*first)] == [0, 1]
        assert batcher.accepted == 2  # the refused item is not counted
        await batcher.close()

    asyncio.run(main())


def test_bad_item_fails_alone() -> None:
    async def main() -> list[Timed[int] | BaseException]:
        batcher = Batcher(Recorder(), max_batch_size=8, window_s=0.02)
        futures = [batcher.submit(i) for i in (1, -2, 3)]
        results = await asyncio.gather(*futures, return_exceptions=True)
        await batcher.close()
        return results

    good, bad, other = asyncio.run(main())
    assert isinstance(bad, CommCPError) and "negative" in str(bad)
    assert getattr(good, "value", None) == 1 and getattr(other, "value", None) == 9


def test_loop_stays_responsive_during_compute() -> None:
    async def main() -> int:
        batcher = Batcher(Recorder(delay_s=0.2), max_batch_size=1)
        future = batcher.submit(2)
        ticks = 0
        while not future.done():
            await asyncio.sleep(0.01)
            ticks += 1
        await batcher.close()
        return ticks

    assert asyncio.run(main()) >= 5


def test_close_fails_queued_items() -> None:
    async def main() -> None:
        batcher = Batcher(Recorder(delay_s=0.1), max_batch_size=1)
        futures = [batcher.submit(i) for i in range(3)]
        await asyncio.sleep(0.02)
        await batcher.close()
        results = await asyncio.gather(*futures, return_exceptions=True)
        assert all(isinstance(r, CommCPError) for r in results[1:])
        with pytest.raises(CommCPError, match="closed"):
            batcher.submit(5)

    asyncio.run(main())
