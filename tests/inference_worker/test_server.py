"""The worker and the agents' client against an oracle replica: in one process over the
in-memory bus (tests.fakes), and as an OS process over Zenoh."""

from __future__ import annotations

import asyncio
import signal
import time
from collections.abc import Awaitable, Callable

import numpy as np
import pytest

from commcp_runtime.bus import Bus, BusConfig
from commcp_runtime.errors import CommCPError, Overloaded
from commcp_runtime.inference import InferenceClient, chat
from commcp_runtime.schema import ChoiceBatch, GenerateBatch
from inference_worker.backends.base import ChoiceItem
from inference_worker.backends.oracle import OracleBackend
from inference_worker.batching import Batcher
from inference_worker.server import WorkerServer
from tests.conftest import Children
from tests.fakes import MemoryNetwork

CONTEXT = {"kind": "object_relevance", "observed": {"category": "pillow"},
           "request": {"qid": "q0", "target_categories": ["bed"]}}  # fmt: skip


def with_worker(scenario: Callable[[Bus, WorkerServer], Awaitable[None]]) -> None:
    """Run ``scenario`` with a client's bus and an oracle worker on another bus of the network."""

    async def main() -> None:
        network = MemoryNetwork()
        async with network.open() as worker_bus:
            server = WorkerServer(worker_bus.as_bus(), OracleBackend(), "oracle", "w0")
            server.serve()
            async with network.open() as bus:
                await scenario(bus.as_bus(), server)
            await server.close()

    asyncio.run(main())


def test_choice_and_generate_through_the_client() -> None:
    async def scenario(bus: Bus, _server: WorkerServer) -> None:
        llm = InferenceClient(bus, "oracle", run="t", sender="r0", timeout=5)
        await llm.wait_ready(5)
        prompt = chat(None, "Is a pillow relevant to a bed?")
        results = await asyncio.gather(*(llm.choice(prompt, ("A", "B", "C", "D"), CONTEXT, seed=s) for s in range(6)))
        assert all(r.oracle and sum(r.probabilities.values()) == pytest.approx(1) for r in results)
        text = await llm.generate(prompt, context=CONTEXT)
        assert text.text.startswith("[oracle]") and "pillow" in text.text
        with pytest.raises(CommCPError, match="'kind'"):
            await llm.choice(prompt, ("A", "B"), {})

    with_worker(scenario)


def test_full_queue_answers_overload() -> None:
    def slow(items: list[ChoiceItem]) -> list[list[float]]:
        time.sleep(0.3)
        return [[0.5, 0.5] for _ in items]

    async def scenario(bus: Bus, server: WorkerServer) -> None:
        server.choices = Batcher(slow, max_batch_size=1, max_pending=1)
        impatient = InferenceClient(bus, "oracle", run="t", sender="r0", timeout=5, coalesce=False, overload_wait_s=0.0)
        await impatient.wait_ready(5)
        calls = [impatient.choice(chat(None, "x"), ("A", "B"), CONTEXT) for _ in range(4)]
        results = await asyncio.gather(*calls, return_exceptions=True)
        errors = [r for r in results if isinstance(r, BaseException)]
        assert errors and all(isinstance(e, Overloaded) for e in errors)
        assert any(not isinstance(r, BaseException) for r in results)
        patient = InferenceClient(bus, "oracle", run="t", sender="r1", timeout=5, coalesce=False)
        await patient.wait_ready(5)
        calls = [patient.choice(chat(None, "x"), ("A", "B"), CONTEXT) for _ in range(4)]
        assert len(await asyncio.gather(*calls)) == 4  # it waited for the queue, and every one got through
        await server.choices.close()

    with_worker(scenario)


def counting(monkeypatch: pytest.MonkeyPatch, batch: type[ChoiceBatch | GenerateBatch] = ChoiceBatch) -> list[int]:
    """Patch the server's handler of ``batch`` messages to record each batch's prompt count."""
    sizes: list[int] = []
    name = "on_choice_batch" if batch is ChoiceBatch else "on_generate_batch"
    original = getattr(WorkerServer, name)

    async def handler(self: WorkerServer, key: str, payload: bytes) -> bytes:
        sizes.append(len(batch.from_bytes(payload).prompts))
        return await original(self, key, payload)  # type: ignore[no-any-return]

    monkeypatch.setattr(WorkerServer, name, handler)
    return sizes


def test_gathered_choices_travel_as_one_batch_with_their_own_results(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    sizes = counting(monkeypatch)

    async def scenario(bus: Bus, _server: WorkerServer) -> None:
        batched = InferenceClient(bus, "oracle", run="t", sender="r0", timeout=5)
        single = InferenceClient(bus, "oracle", run="t", sender="r1", timeout=5, coalesce=False)
        await batched.wait_ready(5)
        await single.wait_ready(5)
        prompt = chat(None, "Is a pillow relevant to a bed?")
        calls = [batched.choice(prompt, ("A", "B", "C", "D"), CONTEXT, seed=s, sim_time=3.0) for s in range(5)]
        calls.insert(2, batched.choice(prompt, ("A", "B"), {}))  # fails alone
        results = await asyncio.gather(*calls, return_exceptions=True)
        assert sizes == [6]
        bad = results.pop(2)
        assert isinstance(bad, CommCPError) and "'kind'" in str(bad)
        alone = [await single.choice(prompt, ("A", "B", "C", "D"), CONTEXT, seed=s) for s in range(5)]
        assert [r.probabilities for r in results] == [r.probabilities for r in alone]  # type: ignore[union-attr]
        lone = await batched.choice(prompt, ("A", "B", "C", "D"), CONTEXT, seed=0)
        assert lone.probabilities == alone[0].probabilities and sizes == [6]  # a lone query goes plain

    with_worker(scenario)


def test_gathered_generations_travel_as_one_batch_with_their_own_results(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    sizes = counting(monkeypatch, GenerateBatch)

    async def scenario(bus: Bus, _server: WorkerServer) -> None:
        batched = InferenceClient(bus, "oracle", run="t", sender="r0", timeout=5)
        single = InferenceClient(bus, "oracle", run="t", sender="r1", timeout=5, coalesce=False)
        await batched.wait_ready(5)
        await single.wait_ready(5)
        prompts = [chat(None, f"Is a {c} relevant to a bed?") for c in ("pillow", "sofa", "lamp", "sink")]
        contexts = [{**CONTEXT, "observed": {"category": c}} for c in ("pillow", "sofa", "lamp", "sink")]
        calls = [batched.generate(p, context=c, seed=i) for i, (p, c) in enumerate(zip(prompts, contexts, strict=True))]
        calls.insert(1, batched.generate(prompts[0], context={"kind": "no such kind"}))  # fails alone
        results = await asyncio.gather(*calls, return_exceptions=True)
        assert sizes == [5]
        bad = results.pop(1)
        assert isinstance(bad, CommCPError) and "no such kind" in str(bad)
        alone = [
            await single.generate(p, context=c, seed=i) for i, (p, c) in enumerate(zip(prompts, contexts, strict=True))
        ]
        assert [r.text for r in results] == [r.text for r in alone]  # type: ignore[union-attr]
        assert len({r.text for r in alone}) == 4

    with_worker(scenario)


def test_a_batch_goes_whole_or_answers_overload(monkeypatch: pytest.MonkeyPatch) -> None:
    sizes = counting(monkeypatch)

    async def scenario(bus: Bus, server: WorkerServer) -> None:
        server.choices = Batcher(OracleBackend().choice_batch, max_pending=3)
        llm = InferenceClient(bus, "oracle", run="t", sender="r0", timeout=5, overload_wait_s=0.0)
        await llm.wait_ready(5)
        results = await asyncio.gather(
            *(llm.choice(chat(None, "x"), ("A", "B"), CONTEXT, seed=s) for s in range(4)), return_exceptions=True
        )
        assert all(isinstance(r, Overloaded) for r in results)
        ok = await asyncio.gather(*(llm.choice(chat(None, "x"), ("A", "B"), CONTEXT, seed=s) for s in range(3)))
        assert len(ok) == 3 and sizes[-1] == 3
        await server.choices.close()

    with_worker(scenario)


def test_each_image_gets_its_own_batch_and_reaches_the_backend(monkeypatch: pytest.MonkeyPatch) -> None:
    sizes = counting(monkeypatch)

    def sees(items: list[ChoiceItem]) -> list[list[float]]:
        return [
            [float(item.image[0, 0, 0]) / 255, 1 - float(item.image[0, 0, 0]) / 255]
            if item.image is not None
            else [0.0, 1.0]
            for item in items
        ]

    async def scenario(bus: Bus, server: WorkerServer) -> None:
        server.choices = Batcher(sees)
        vlm = InferenceClient(bus, "oracle", run="t", sender="r0", timeout=5)
        await vlm.wait_ready(5)
        dark, light = np.zeros((2, 2, 3), np.uint8), np.full((2, 2, 3), 255, np.uint8)
        results = await asyncio.gather(
            vlm.choice(chat(None, "a"), ("Yes", "No"), image=dark),
            vlm.choice(chat(None, "b"), ("Yes", "No")),
            vlm.choice(chat(None, "c"), ("Yes", "No"), image=light),
            vlm.choice(chat(None, "d"), ("Yes", "No"), image=dark),
        )
        assert [r.probabilities["Yes"] for r in results] == [0.0, 0.0, 1.0, 0.0]
        assert sizes == [3]  # the light image's lone prompt goes as a plain query
        await server.choices.close()

    with_worker(scenario)


@pytest.mark.slow  # a worker process over Zenoh: end to end
def test_worker_process_serves_and_stops_on_sigterm(children: Children, endpoint: str) -> None:
    proc = children.start("-m", "inference_worker", "--replica", "p0", "--listen", endpoint)

    async def scenario() -> None:
        async with await Bus.open(BusConfig(connect=(endpoint,))) as bus:
            llm = InferenceClient(bus, "oracle", run="t", sender="r0", timeout=5)
            await llm.wait_ready(20)
            await asyncio.sleep(0.2)
            assert llm.replicas() == ["p0"]
            result = await llm.choice(chat(None, "x"), ("A", "B", "C", "D"), CONTEXT)
            assert result.oracle and result.backend == "oracle"

    asyncio.run(scenario())
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=5) == 0


def test_a_query_waits_for_a_replica_that_comes_back() -> None:
    """No live replica: the query waits (here 0.8 s) until one serves, then gets its answer."""

    async def main() -> float:
        network = MemoryNetwork()
        async with network.open() as bus:
            llm = InferenceClient(bus.as_bus(), "oracle", run="t", sender="r0", timeout=5, replica_wait_s=20)
            prompt = chat(None, "Is a pillow relevant to a bed?")
            loop = asyncio.get_running_loop()
            start = loop.time()
            pending = asyncio.ensure_future(llm.choice(prompt, ("A", "B", "C", "D"), CONTEXT))
            await asyncio.sleep(0.8)
            assert not pending.done()
            async with network.open() as worker_bus:
                server = WorkerServer(worker_bus.as_bus(), OracleBackend(), "oracle", "w-late")
                server.serve()
                result = await asyncio.wait_for(pending, 20)
                await server.close()
            assert result.oracle
            return loop.time() - start

    assert asyncio.run(main()) >= 0.8


def test_no_replica_within_the_wait_is_one_clear_error() -> None:
    async def main() -> None:
        async with MemoryNetwork().open() as bus:
            llm = InferenceClient(bus.as_bus(), "oracle", run="t", sender="r0", timeout=5, replica_wait_s=0.5)
            with pytest.raises(CommCPError, match="no live inference replica for model 'oracle' within 0 s"):
                await asyncio.wait_for(llm.choice(chat(None, "x"), ("A", "B"), CONTEXT), 10)

    asyncio.run(main())


@pytest.mark.slow  # a worker process over Zenoh: end to end
def test_a_query_whose_replica_dies_goes_to_the_restarted_one(children: Children, endpoint: str) -> None:
    """The replica process is killed while it holds a query; the same replica id comes back
    (as a supervisor restarts it) and the query is answered, using no failed attempt."""
    argv = (
        "-m",
        "commcp_apps",
        "worker",
        "--replica",
        "w0",
        "--connect",
        endpoint,
        "--batch-window-ms",
        "3000",
    )  # the first query waits 3 s in the batcher

    async def main() -> None:
        async with await Bus.open(BusConfig(listen=(endpoint,))) as bus:
            llm = InferenceClient(bus, "oracle", run="t", sender="r0", timeout=30, attempts=1, replica_wait_s=60)
            first = children.start(*argv)
            await llm.wait_ready(60)
            await asyncio.sleep(0.3)
            pending = asyncio.ensure_future(
                llm.choice(chat(None, "Is a pillow relevant?"), ("A", "B", "C", "D"), CONTEXT)
            )
            await asyncio.sleep(1.0)
            first.send_signal(signal.SIGKILL)
            first.wait(10)
            assert not pending.done()
            children.start(*argv)
            result = await asyncio.wait_for(pending, 60)
            assert result.oracle and sum(result.probabilities.values()) == pytest.approx(1)

    asyncio.run(main())
