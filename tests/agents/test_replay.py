"""A restarted agent re-lives its past views with many prompts in flight, and ends in the
same state as re-living them one at a time."""

from __future__ import annotations

import asyncio
import dataclasses
from collections.abc import AsyncIterator

import numpy as np

from commcp_runtime.inference import InferenceClient
from commcp_runtime.schema import EpisodeSpec, ObjectInfo, Observation
from inference_worker.backends.oracle import OracleBackend
from inference_worker.server import WorkerServer
from tests.fakes import MemoryNetwork

from .helpers import commcp_brain, episode, serve_answer_key

H, W = 48, 64


def counting_episode() -> EpisodeSpec:
    """q0 counts pillows: its prompts are about every pillow detected so far."""
    spec = episode()
    q0 = dataclasses.replace(
        spec.questions[0],
        qtype="counting",
        text="How many pillows are there in bedroom 1?",
        choices=("1", "2", "3", "4"),
        attribute="count",
        room="bedroom 1",
    )
    return dataclasses.replace(spec, questions=(q0, spec.questions[1]))


def view(step: int) -> Observation:
    """Views whose objects change from step to step, so the detections grow as they go."""
    rng = np.random.default_rng(step)
    depth = rng.uniform(1.0, 9.0, (H, W)).astype(np.float32)
    instance = np.zeros((H, W), np.int32)
    objs = []
    for k, (cat, colour) in enumerate((("pillow", "red"), ("sofa", "blue"), ("tv", "black"))):
        if (step + k) % 2 == 0:
            iid = (7 if step < 6 else 8) if cat == "pillow" else 20 + k
            instance[5 * k : 5 * k + 10, 10:30] = iid
            objs.append(
                ObjectInfo(
                    instance_id=iid,
                    category=cat,
                    colour=colour,
                    position=(2.0 + k, 1.5 + step, 0.5),
                    room="bedroom 1",
                    state="",
                    pixels=100 + 30 * step,
                )
            )
    return Observation(
        run="t",
        sender="sim",
        seq=step,
        sim_time=3.0 * step,
        robot="r0",
        step=step,
        pose=(1.0 + 0.3 * step, 1.0 + 0.2 * step, 0.4 * step),
        rgb=rng.integers(0, 255, (H, W, 3), np.uint8),
        depth=depth,
        instance=instance,
        visible=tuple(objs),
        marks=(),
        path_length=0.0,
        reason="",
    )


async def views(count: int) -> AsyncIterator[Observation]:
    for step in range(count):
        await asyncio.sleep(0)
        yield view(step)


def relive(window: int, count: int = 12) -> tuple[object, ...]:
    async def main() -> tuple[object, ...]:
        network = MemoryNetwork()
        async with network.open() as worker_bus:
            server = WorkerServer(worker_bus.as_bus(), OracleBackend(), "oracle", "w0")
            server.serve()
            serve_answer_key(worker_bus.as_bus(), episode(), {"bedroom 1": (7, 8, 21, 22)})
            async with network.open() as bus:
                client = InferenceClient(bus.as_bus(), "oracle", run="t", sender="r0", timeout=10)
                await client.wait_ready(5)
                brain = commcp_brain(client, counting_episode())
                assert await brain.replay(views(count), window=window) == count
                values = brain.explorer.values.final(["q0"])
                state = (
                    brain.book.tracker("q0").history[:],
                    sorted(brain.detections.best.items()),
                    brain.explorer.grids.occupied.tobytes(),
                    values.tobytes(),
                )
            await server.close()
        return state

    return asyncio.run(main())


def test_pipelined_replay_rebuilds_the_same_state_as_one_view_at_a_time() -> None:
    one_by_one = relive(window=1)
    pipelined = relive(window=8)
    history = one_by_one[0]
    assert isinstance(history, list) and len(history) == 12  # every view asked q0 again, in order
    assert [t for t, _, _ in history] == [3.0 * s for s in range(12)]
    assert pipelined == one_by_one
