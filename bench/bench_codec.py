"""Codec cost of the messages an agent step makes: construct (validate), encode, decode.

    python bench/bench_codec.py [--repeat N]

Prints microseconds per operation for a ChoiceQuery like the agent's (question, 10 visible
objects in the context) and its ChoiceReply, and for a 320x240 Observation.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from commcp_runtime.schema import ObjectInfo, Observation
from commcp_runtime.schema.codec import to_json
from commcp_runtime.schema.messages import ChatMessage, ChoiceQuery, ChoiceReply


def _objects(n: int) -> tuple[ObjectInfo, ...]:
    return tuple(
        ObjectInfo(
            instance_id=i + 1,
            category="chair",
            colour="red",
            position=(1.0 * i, 2.0, 0.5),
            room="kitchen",
            state="",
            pixels=100 + i,
        )
        for i in range(n)
    )


def _query(objects: tuple[ObjectInfo, ...]) -> ChoiceQuery:
    context = {
        "kind": "answer",
        "question": {"qid": "q0", "text": "Is the TV on?", "choices": ["A", "B"]},
        "visible": [to_json(o) for o in objects],
    }
    return ChoiceQuery(
        run="bench",
        sender="r0",
        seq=1,
        sim_time=1.0,
        model="oracle",
        messages=(
            ChatMessage(role="system", content="You are a robot." * 5),
            ChatMessage(role="user", content="Question: is the TV on? " * 20),
        ),
        options=("A", "B", "C", "D"),
        context=context,
        seed=7,
    )


def _time(label: str, fn: Callable[[], Any], repeat: int) -> None:
    fn()
    start = time.perf_counter()
    for _ in range(repeat):
        fn()
    print(f"{label:<34} {(time.perf_counter() - start) / repeat * 1e6:9.1f} us")


def _reply() -> ChoiceReply:
    return ChoiceReply(
        run="bench",
        sender="w",
        seq=1,
        sim_time=1.0,
        model="oracle",
        backend="oracle",
        options=("A", "B", "C", "D"),
        probabilities=(0.1, 0.2, 0.3, 0.4),
        error="",
        queue_s=0.001,
        compute_s=0.002,
        batch_size=1,
        replica="w-0",
    )


def _observation(objects: tuple[ObjectInfo, ...]) -> Observation:
    """A 320x240 observation of random pixels (seeded) seeing ``objects``."""
    rng = np.random.default_rng(0)
    return Observation(
        run="bench",
        sender="sim",
        seq=1,
        sim_time=1.0,
        robot="r0",
        step=1,
        pose=(1.0, 2.0, 0.0),
        rgb=rng.integers(0, 255, (240, 320, 3), dtype=np.uint8),
        depth=rng.random((240, 320), dtype=np.float32),
        instance=rng.integers(0, 50, (240, 320), dtype=np.int32),
        visible=objects,
        marks=(),
        path_length=0.0,
        reason="",
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=2000)
    args = parser.parse_args()
    objects = _objects(10)
    query = _query(objects)
    wire = query.to_bytes()
    reply = _reply()
    reply_wire = reply.to_bytes()
    obs = _observation(objects)
    obs_wire = obs.to_bytes()
    _time("ChoiceQuery construct", lambda: _query(objects), args.repeat)
    _time("ChoiceQuery encode", query.to_bytes, args.repeat)
    _time("ChoiceQuery decode", lambda: ChoiceQuery.from_bytes(wire), args.repeat)
    _time("ChoiceReply encode + decode", lambda: ChoiceReply.from_bytes(reply.to_bytes()), args.repeat)
    _time("ChoiceReply decode", lambda: ChoiceReply.from_bytes(reply_wire), args.repeat)
    _time("Observation 320x240 encode", obs.to_bytes, max(1, args.repeat // 10))
    _time("Observation 320x240 decode", lambda: Observation.from_bytes(obs_wire), max(1, args.repeat // 10))


if __name__ == "__main__":
    main()
