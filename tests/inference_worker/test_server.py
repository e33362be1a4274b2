"""The worker over Zenoh: the agents' client against an oracle replica (one process)."""

from __future__ import annotations

import asyncio
import signal
import time
from collections.abc import Awaitable, Callable

import pytest

from commcp_runtime.bus import Bus, BusConfig
from commcp_runtime.errors import CommCPError
from commcp_runtime.inference import InferenceClient, chat
from inference_worker.backends.base import ChoiceItem
from inference_worker.backends.oracle import OracleBackend
from inference_worker.batching import Batcher
from inference_worker.server import WorkerServer

from ..conftest import Children

CONTEXT = {"kind": "object_relevance", "observed": {"category": "pillow"},
           "request": {"qid": "q0", "target_categories": ["bed"]}}  # fmt: skip


def with_worker(port: int, scenario: Callable[[Bus, WorkerServer], Awaitable[None]]) -> None:
    async def main() -> None:
        endpoint = f"tcp/127.0.0.1:{port}"
        async with await Bus.open(BusConfig(listen=(endpoint,))) as worker_bus:
            server = WorkerServer(worker_bus, OracleBackend(), "oracle", "w0")
            server.serve()
            async with await Bus.open(BusConfig(connect=(endpoint,))) as bus:
                await scenario(bus, server)
            await server.close()

    asyncio.run(main())


def test_choice_and_generate_through_the_client(port: int) -> None:
    async def scenario(bus: Bus, _server: WorkerServer) -> None:
        llm = InferenceClient(bus, "oracle", run="t", sender="r0", timeout=5)
        await llm.wait_ready(5)
        await asyncio.sleep(0.2)  # queryable declarations spread after the token
        prompt = chat(None, "Is a pillow relevant to a bed?")
        results = await asyncio.gather(
            *(llm.choice(prompt, ("A", "B", "C", "D"), CONTEXT, seed=s) for s in range(6))
        )
        assert all(r.oracle and sum(r.probabilities.values()) == pytest.approx(1) for r in results)
        text = await llm.generate(prompt, context=CONTEXT)
        assert text.text.startswith("[oracle]") and "pillow" in text.text
        with pytest.raises(CommCPError, match="'kind'"):
            await llm.choice(prompt, ("A", "B"), {})

    with_worker(port, scenario)


def test_full_queue_answers_overload(port: int) -> None:
    def slow(items: list[ChoiceItem]) -> list[list[float]]:
        time.sleep(0.3)
        return [[0.5, 0.5] for _ in items]

    async def scenario(bus: Bus, server: WorkerServer) -> None:
        server.choices = Batcher(slow, max_batch_size=1, max_pending=1)
        llm = InferenceClient(bus, "oracle", run="t", sender="r0", timeout=5)
        await llm.wait_ready(5)
        await asyncio.sleep(0.2)
        calls = [llm.choice(chat(None, "x"), ("A", "B"), CONTEXT) for _ in range(4)]
        results = await asyncio.gather(*calls, return_exceptions=True)
        errors = [r for r in results if isinstance(r, BaseException)]
        assert errors and all("overload" in str(e) for e in errors)
        assert any(not isinstance(r, BaseException) for r in results)
        await server.choices.close()

    with_worker(port, scenario)


def test_worker_process_serves_and_stops_on_sigterm(children: Children, port: int) -> None:
    endpoint = f"tcp/127.0.0.1:{port}"
    proc = children.start("-m", "inference_worker", "--backend", "oracle", "--model", "oracle",
                          "--replica", "p0", "--listen", endpoint)  # fmt: skip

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
