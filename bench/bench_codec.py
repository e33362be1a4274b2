"""Codec cost of the messages an agent step makes: construct (validate), encode, decode.

    python bench/bench_codec.py [--repeat N]

Prints microseconds per operation (the best of 5 rounds) for a ChoiceQuery like the agent's (question, 10 visible
objects in the context) and its ChoiceReply, for a 320x240 Observation, and for a batch of
64 relevance choice prompts (the judge's second stage: one object against 64 partner
requests, the prompts' own text and context) and its reply, per batch.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from agents import prompts
from commcp_runtime.schema import ObjectInfo, Observation
from commcp_runtime.schema.codec import to_json
from commcp_runtime.schema.messages import (
    ChatMessage,
    ChoiceBatch,
    ChoiceBatchReply,
    ChoiceOutcome,
    ChoicePrompt,
    ChoiceQuery,
    ChoiceReply,
)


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


def _time(label: str, fn: Callable[[], Any], repeat: int, rounds: int = 5) -> None:
    """The best of ``rounds`` rounds of ``repeat`` calls, per call (the least disturbed by the
    machine's other load)."""
    fn()
    best = float("inf")
    for _ in range(rounds):
        start = time.perf_counter()
        for _ in range(repeat):
            fn()
        best = min(best, (time.perf_counter() - start) / repeat)
    print(f"{label:<34} {best * 1e6:9.1f} us")


# A worker reply's envelope and figures, as the worker fills them in.
_REPLY: dict[str, Any] = {
    "run": "bench",
    "sender": "w",
    "seq": 1,
    "sim_time": 1.0,
    "model": "oracle",
    "backend": "oracle",
    "error": "",
    "queue_s": 0.001,
    "compute_s": 0.002,
    "replica": "w-0",
}


def _reply() -> ChoiceReply:
    return ChoiceReply(**_REPLY, options=("A", "B", "C", "D"), probabilities=(0.1, 0.2, 0.3, 0.4), batch_size=1)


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


def _relevance_batch(obj: ObjectInfo, n: int = 64) -> ChoiceBatch:
    """``n`` relevance choice prompts about ``obj``, one per partner request (as the judge asks)."""
    observed = f"a {obj.category}"
    out = []
    for i in range(n):
        target = f"the red cushion number {i}"
        analysis = "The sofa is often near cushions, so it may be relevant. " * 3
        messages = (
            ChatMessage(role="system", content=prompts.ONE_LETTER_SYSTEM),
            ChatMessage(role="user", content=prompts.relevance_choice_user(observed, target, analysis, "paper")),
        )
        context = {
            "kind": "object_relevance",
            "observed": to_json(obj),
            "request": {"qid": f"r{i % 31}-q{i % 3}", "target_categories": ["cushion"]},
            "analysis": True,
        }
        out.append(ChoicePrompt(messages=messages, options=("A", "B", "C", "D"), context=context, seed=i))
    return ChoiceBatch(run="bench", sender="r0", seq=1, sim_time=1.0, model="oracle", prompts=tuple(out))


def _batch_reply(n: int = 64) -> ChoiceBatchReply:
    outcome = ChoiceOutcome(probabilities=(0.1, 0.2, 0.3, 0.4), error="")
    return ChoiceBatchReply(**_REPLY, batch_size=n, outcomes=(outcome,) * n)


def _batches(objects: tuple[ObjectInfo, ...], repeat: int) -> None:
    batch, reply = _relevance_batch(objects[0]), _batch_reply()
    wire, reply_wire = batch.to_bytes(), reply.to_bytes()
    print(f"(a batch of {len(batch.prompts)} prompts: {len(wire)} bytes; its reply {len(reply_wire)} bytes)")
    _time("ChoiceBatch x64 construct", lambda: _relevance_batch(objects[0]), repeat)
    _time("ChoiceBatch x64 encode", batch.to_bytes, repeat)
    _time("ChoiceBatch x64 decode", lambda: ChoiceBatch.from_bytes(wire), repeat)
    _time("ChoiceBatchReply x64 encode", reply.to_bytes, repeat)
    _time("ChoiceBatchReply x64 decode", lambda: ChoiceBatchReply.from_bytes(reply_wire), repeat)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=1000)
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
    _batches(objects, max(1, args.repeat // 20))


if __name__ == "__main__":
    main()
