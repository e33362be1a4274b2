"""The worker's answer keys: asked of the run's sim host once, shared, checked."""

from __future__ import annotations

import asyncio
import dataclasses

import pytest

from commcp_runtime import keys
from commcp_runtime.errors import BusError, CommCPError
from commcp_runtime.schema import AnswerKey, RoomObjects
from inference_worker.answer_keys import AnswerKeys


def key_of(run: str) -> AnswerKey:
    rooms = (RoomObjects(room="kitchen", objects=(1, 2)), RoomObjects(room="hall", objects=()))
    return AnswerKey(run=run, sender="sim", seq=0, sim_time=0.0, scene_id="s", rooms=rooms)


class SimHostBus:
    """Answers ``sim/answer-key`` queries as the sim host would; counts them."""

    def __init__(self, served: dict[str, AnswerKey]) -> None:
        self.served = served
        self.asked: list[str] = []

    async def query_one(self, key: str, payload: bytes = b"", timeout: float = 10.0) -> bytes:
        self.asked.append(key)
        await asyncio.sleep(0.01)
        run = key.split("/")[1]
        if run not in self.served:
            raise BusError(f"query {key}: no reply")
        return self.served[run].to_bytes()


def test_a_run_is_asked_once_and_its_askers_share_the_answer() -> None:
    bus = SimHostBus({"a": key_of("a")})
    store = AnswerKeys(bus)

    async def main() -> list[dict[str, object]]:
        return list(await asyncio.gather(*(store.context("a") for _ in range(5))))

    contexts = asyncio.run(main())
    assert bus.asked == [keys.sim_answer_key("a")]
    assert contexts[0] == {"scene_id": "s", "rooms": {"kitchen": [1, 2], "hall": []}}
    assert all(c == contexts[0] for c in contexts)


def test_a_missing_key_fails_and_is_asked_again_later() -> None:
    bus = SimHostBus({})
    store = AnswerKeys(bus)
    with pytest.raises(CommCPError, match="no answer key for run 'b'"):
        asyncio.run(store.context("b"))
    bus.served["b"] = key_of("b")
    assert asyncio.run(store.context("b"))["scene_id"] == "s"
    assert len(bus.asked) == 2


def test_a_key_of_another_run_is_refused() -> None:
    store = AnswerKeys(SimHostBus({"c": key_of("other")}))
    with pytest.raises(CommCPError, match="names run 'other'"):
        asyncio.run(store.context("c"))


def test_only_the_latest_runs_are_kept() -> None:
    bus = SimHostBus({r: key_of(r) for r in "xyz"})
    store = AnswerKeys(bus, max_runs=2)

    async def main() -> None:
        for run in ("x", "y", "z", "x"):
            await store.context(run)

    asyncio.run(main())
    assert [k.split("/")[1] for k in bus.asked] == ["x", "y", "z", "x"]


def test_a_run_id_reused_for_another_scene_gets_that_scenes_key() -> None:
    bus = SimHostBus({"d": key_of("d")})  # scene "s"
    store = AnswerKeys(bus)

    async def main() -> None:
        assert (await store.context("d", "s"))["scene_id"] == "s"
        bus.served["d"] = dataclasses.replace(key_of("d"), scene_id="t")  # the run id's next episode
        assert (await store.context("d", "t"))["scene_id"] == "t"
        with pytest.raises(CommCPError, match="of scene 't', not 'u'"):
            await store.context("d", "u")

    asyncio.run(main())
    assert len(bus.asked) == 3
