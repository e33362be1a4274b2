"""An agent step's prompts travel as a few batches, and give the same step as one by one."""

from __future__ import annotations

import asyncio
from collections.abc import Awaitable, Callable

import numpy as np
import pytest

from agents.agent import AgentBrain
from commcp_runtime.inference import InferenceClient
from commcp_runtime.schema import ObjectInfo, Observation, Request
from inference_worker.backends.oracle import OracleBackend
from inference_worker.server import WorkerServer
from tests.fakes import MemoryNetwork

from .helpers import commcp_brain, episode, serve_answer_key


def visible_objects() -> tuple[ObjectInfo, ...]:
    """A sofa (instance 11) and a bed (instance 12) in bedroom 1."""
    return (
        ObjectInfo(
            instance_id=11,
            category="sofa",
            colour="red",
            position=(3.0, 1.5, 0.5),
            room="bedroom 1",
            state="",
            pixels=400,
        ),
        ObjectInfo(
            instance_id=12,
            category="bed",
            colour="white",
            position=(3.5, 2.0, 0.3),
            room="bedroom 1",
            state="",
            pixels=200,
        ),
    )


def observation(step: int) -> Observation:
    h, w = 48, 64
    depth = np.full((h, w), 3.0, np.float32)
    instance = np.zeros((h, w), np.int32)
    instance[10:30, 20:40] = 11
    instance[30:40, 40:60] = 12
    objs = visible_objects()
    return Observation(
        run="t",
        sender="sim",
        seq=step,
        sim_time=3.0 * step,
        robot="r0",
        step=step,
        pose=(1.0, 1.0, 0.0),
        rgb=np.zeros((h, w, 3), np.uint8),
        depth=depth,
        instance=instance,
        visible=objs,
        marks=(),
        path_length=0.0,
        reason="",
    )


def counting(monkeypatch: pytest.MonkeyPatch) -> dict[str, int]:
    """Count the queries the worker serves, per kind."""
    seen = {"choice": 0, "choice-batch": 0, "generate": 0, "generate-batch": 0}

    Handler = Callable[[WorkerServer, str, bytes], Awaitable[bytes]]

    def wrap(kind: str, original: Handler) -> Handler:
        async def handler(self: WorkerServer, key: str, payload: bytes) -> bytes:
            seen[kind] += 1
            return await original(self, key, payload)

        return handler

    for kind in seen:
        name = "on_" + kind.replace("-", "_")
        monkeypatch.setattr(WorkerServer, name, wrap(kind, getattr(WorkerServer, name)))
    return seen


def brain_asked_about_q1(client: InferenceClient) -> AgentBrain:
    """r0's commcp brain that r1 has asked about q1 (the tv's colour)."""
    brain = commcp_brain(client)
    brain.receive(
        [
            Request(
                run="t",
                sender="r1",
                seq=0,
                sim_time=0.0,
                qid="q1",
                question="What colour is the tv?",
                target_categories=("tv",),
            )
        ],
        0.0,
    )
    return brain


async def think(brain: AgentBrain, steps: int) -> list[tuple[object, ...]]:
    """Each step's decision, charged message types, accepted answers and q0's history."""
    out: list[tuple[object, ...]] = []
    for step in range(steps):
        decision, sent = await brain.think(observation(step))
        out.append(
            (
                repr(decision),
                [type(m).__name__ for m in sent.charged],
                sorted(brain.book.accepted),
                brain.book.tracker("q0").history[:],
            )
        )
    return out


def run_steps(coalesce: bool, steps: int = 3) -> list[tuple[object, ...]]:
    async def main() -> list[tuple[object, ...]]:
        network = MemoryNetwork()
        async with network.open() as worker_bus:
            server = WorkerServer(worker_bus.as_bus(), OracleBackend(), "oracle", "w0")
            server.serve()
            serve_answer_key(worker_bus.as_bus(), episode(), {"bedroom 1": (11, 12)})
            async with network.open() as bus:
                client = InferenceClient(bus.as_bus(), "oracle", run="t", sender="r0", timeout=10, coalesce=coalesce)
                await client.wait_ready(5)
                out = await think(brain_asked_about_q1(client), steps)
            await server.close()
        return out

    return asyncio.run(main())


def test_a_step_asks_its_prompts_in_a_few_batches_with_the_same_outcome(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    seen = counting(monkeypatch)
    batched = run_steps(coalesce=True)
    batched_counts = dict(seen)
    for kind in seen:
        seen[kind] = 0
    single = run_steps(coalesce=False)
    assert batched == single
    # one by one, 3 steps ask 20 prompts: answer and view relevance of q0 and q1, the
    # judgments of the 2 objects (first step), explore worth and direction of q0
    assert seen == {"choice": 20, "choice-batch": 0, "generate": 2, "generate-batch": 0}
    # batched: per step one batch for the questions and the objects, one for the values,
    # plus the judges' second stage after their generations in the first step
    assert batched_counts["choice-batch"] >= 2 * 3
    assert batched_counts["choice-batch"] + batched_counts["choice"] <= 2 * 3 + 2
    # the judges' two analyses (first step) go out as one generation batch
    assert (batched_counts["generate-batch"], batched_counts["generate"]) == (1, 0)
