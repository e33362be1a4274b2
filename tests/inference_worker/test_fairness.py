"""Fair inference under a greedy robot: the batcher serves requesters round-robin.

Nothing here is timed on the wall clock: a gate holds the first batch in the backend until
the other requester has queued, and the checks count batches and positions, so they hold
on a loaded machine.
"""

from __future__ import annotations

import asyncio
import threading

import pytest

from commcp_runtime.bus import Bus
from commcp_runtime.inference import InferenceClient, chat
from inference_worker.backends.base import ChoiceItem
from inference_worker.backends.oracle import OracleBackend
from inference_worker.batching import Batcher, OverloadError
from inference_worker.server import WorkerServer
from tests.inference_worker.test_server import CONTEXT, with_worker

Item = tuple[str, int]  # (requester, number)


class Gated:
    """A batch function that records each batch and holds the first until released."""

    def __init__(self) -> None:
        self.batches: list[list[Item]] = []
        self.started = threading.Event()
        self.release = threading.Event()

    def __call__(self, items: list[Item]) -> list[int]:
        self.batches.append(list(items))
        self.started.set()
        if not self.release.wait(30):
            raise TimeoutError("the test never released the first batch")
        return [n for _, n in items]


async def started(gate: threading.Event) -> None:
    """Wait (in the loop, 30 s at most) until the backend holds its first batch."""
    async with asyncio.timeout(30):
        while not gate.is_set():
            await asyncio.sleep(0.005)


def flood_and_one(greedy: list[str], n: int, max_batch_size: int) -> list[list[Item]]:
    """Each greedy requester queues ``n`` items; once the first batch computes, r0 queues one."""

    async def main() -> list[list[Item]]:
        run = Gated()
        batcher: Batcher[Item, int] = Batcher(run, max_batch_size=max_batch_size, window_s=0.0)
        futures = [batcher.submit((g, i), g) for i in range(n) for g in greedy]
        await started(run.started)
        futures.append(batcher.submit(("r0", 0), "r0"))
        run.release.set()
        async with asyncio.timeout(30):
            results = await asyncio.gather(*futures)
        assert [r.value for r in results[:-1]] == [i for i in range(n) for _ in greedy] and results[-1].value == 0
        await batcher.close()
        return run.batches

    return asyncio.run(main())


def where(batches: list[list[Item]], item: Item) -> tuple[int, int]:
    """(batch index, position in it) of ``item``."""
    return next((b, batch.index(item)) for b, batch in enumerate(batches) if item in batch)


@pytest.mark.parametrize("n", [20, 200])
def test_a_flood_delays_a_partners_prompt_by_one_batch_at_most(n: int) -> None:
    batches = flood_and_one(["r1"], n, max_batch_size=8)
    # batch 0 was computing when r0 submitted; r0's prompt is in the next one, after at most
    # one prompt of r1 (the one whose turn came first)
    assert where(batches, ("r0", 0)) in ((1, 0), (1, 1))
    assert sum(len(b) for b in batches) == n + 1


def test_the_bound_with_several_greedy_requesters_and_batching_off() -> None:
    greedy = ["r1", "r2", "r3"]
    batches = flood_and_one(greedy, 50, max_batch_size=1)
    index, _ = where(batches, ("r0", 0))
    assert 1 <= index <= len(greedy) + 1  # at most one prompt of each other requester first
    batches = flood_and_one(greedy, 50, max_batch_size=2)
    index, _ = where(batches, ("r0", 0))
    assert index <= 1 + -(-len(greedy) // 2)  # within ceil(R / max_batch_size) batches of its own


def test_one_requester_cannot_fill_the_queue_for_the_others() -> None:
    async def main() -> None:
        run = Gated()
        batcher: Batcher[Item, int] = Batcher(run, max_batch_size=1, max_pending=10, max_pending_each=5)
        first = batcher.submit(("r1", -1), "r1")
        await started(run.started)  # that one is in the backend, no longer queued
        flood = batcher.submit_many([("r1", i) for i in range(5)], "r1")
        with pytest.raises(OverloadError, match="'r1'"):
            batcher.submit(("r1", 99), "r1")
        assert batcher.queued("r1") == 5 and batcher.pending == 5
        mine = batcher.submit_many([("r0", i) for i in range(5)], "r0")  # r0's share is untouched
        with pytest.raises(OverloadError, match="queue full"):
            batcher.submit(("r2", 0), "r2")  # the queue as a whole is full
        run.release.set()
        async with asyncio.timeout(30):
            await asyncio.gather(first, *flood, *mine)
        await batcher.close()

    asyncio.run(main())


def test_a_single_requester_is_served_in_order() -> None:
    async def main() -> list[list[Item]]:
        run = Gated()
        run.release.set()
        batcher: Batcher[Item, int] = Batcher(run, max_batch_size=4, window_s=0.0)
        async with asyncio.timeout(30):
            await asyncio.gather(*(batcher.submit(("r1", i)) for i in range(10)))
        await batcher.close()
        return run.batches

    batches = asyncio.run(main())
    assert [n for batch in batches for _, n in batch] == list(range(10))


def oracle_items() -> list[ChoiceItem]:
    prompt = tuple((m.role, m.content) for m in chat(None, "Is a pillow relevant to a bed?"))
    return [ChoiceItem(messages=prompt, options=("A", "B", "C", "D"), context=CONTEXT, seed=s) for s in range(12)]


def test_oracle_results_do_not_depend_on_the_batch_or_the_requesters() -> None:
    backend = OracleBackend()
    items = oracle_items()
    alone = [backend.choice_batch([item])[0] for item in items]

    async def main(requesters: list[str], size: int) -> list[list[float]]:
        batcher = Batcher(backend.choice_batch, max_batch_size=size, window_s=0.0)
        futures = [batcher.submit(item, requesters[i % len(requesters)]) for i, item in enumerate(items)]
        async with asyncio.timeout(30):
            results = await asyncio.gather(*futures)
        await batcher.close()
        return [r.value for r in results]

    assert asyncio.run(main(["r0"], 16)) == alone
    assert asyncio.run(main(["r0", "r1", "r1", "r2"], 5)) == alone


def test_the_worker_serves_requesters_by_run_and_sender() -> None:
    run = Gated()

    def choice_batch(items: list[ChoiceItem]) -> list[list[float]]:
        run([(str(item.seed), len(item.options)) for item in items])
        return [[0.5, 0.5] for _ in items]

    async def scenario(bus: Bus, server: WorkerServer) -> None:
        server.choices = Batcher(choice_batch, max_batch_size=4, window_s=0.0, max_pending=64, max_pending_each=32)
        greedy = InferenceClient(bus, "oracle", run="t", sender="r1", timeout=30, overload_wait_s=0.0)
        partner = InferenceClient(bus, "oracle", run="t", sender="r0", timeout=30)
        await greedy.wait_ready(10)
        flood = [greedy.choice(chat(None, "x"), ("A", "B"), CONTEXT, seed=100 + s) for s in range(20)]
        flooding = asyncio.gather(*flood)
        await started(run.started)
        mine = asyncio.ensure_future(partner.choice(chat(None, "y"), ("A", "B"), CONTEXT, seed=7))
        async with asyncio.timeout(30):
            while server.choices.queued(("t", "r0")) == 0:  # r0's prompt has reached the queue
                await asyncio.sleep(0.005)
        run.release.set()
        async with asyncio.timeout(30):
            await asyncio.gather(flooding, mine)
        assert where(run.batches, ("7", 2))[0] == 1  # in the batch after the one computing
        await server.choices.close()

    with_worker(scenario)
