"""What the in-memory bus does beyond the checks it shares with the real one
(tests/fakes/test_conformance.py): networks apart, closing, refusals."""

from __future__ import annotations

import asyncio

import pytest

from commcp_runtime.errors import BusError, NoResponder, RemoteError, SchemaError
from tests.fakes import MemoryNetwork


async def echo(_key: str, payload: bytes) -> bytes:
    return payload


def test_two_networks_do_not_see_each_other() -> None:
    async def scenario() -> None:
        here, there = MemoryNetwork().open(), MemoryNetwork().open()
        sub = there.subscribe("t/**")
        there.queryable("t/q", echo)
        there.declare_token("t/alive/x")
        here.publish("t/x", b"1")
        await asyncio.sleep(0.01)
        assert sub.get_nowait() is None
        with pytest.raises(NoResponder):
            await here.query_one("t/q", timeout=1)
        with pytest.raises(BusError):
            await here.wait_for_member("t/alive/*", timeout=0.05)

    asyncio.run(scenario())


def test_a_sample_arrives_on_the_loop_later_never_inside_publish() -> None:
    async def scenario() -> None:
        bus = MemoryNetwork().open()
        sub = bus.subscribe("t/x")
        bus.publish("t/x", b"1")
        assert sub.get_nowait() is None
        await asyncio.sleep(0)
        sample = sub.get_nowait()
        assert sample is not None and sample.payload == b"1"

    asyncio.run(scenario())


def test_a_closed_bus_hears_nothing_serves_nothing_and_its_tokens_leave() -> None:
    async def scenario() -> None:
        network = MemoryNetwork()
        a, b = network.open(), network.open()
        heard: list[bytes] = []
        a.subscribe_callback("t/x", lambda s: heard.append(s.payload))
        a.queryable("t/q", echo)
        a.declare_token("t/alive/a")
        watcher = b.watch_members("t/alive/*")
        await watcher.wait_until(bool, timeout=1)
        b.publish("t/x", b"before")
        await a.close()
        await a.close()  # idempotent
        b.publish("t/x", b"after")
        await watcher.wait_until(lambda m: not m, timeout=1)
        assert heard == [] and a.closed  # not even what was on its way when it closed
        with pytest.raises(NoResponder):
            await b.query_one("t/q", timeout=1)

    asyncio.run(scenario())


def test_a_queryable_closed_while_it_answers_sends_nothing() -> None:
    async def scenario() -> None:
        network = MemoryNetwork()
        a, b = network.open(), network.open()
        started = asyncio.Event()

        async def slow(_key: str, _payload: bytes) -> bytes:
            started.set()
            await asyncio.sleep(0.2)
            return b"late"

        a.queryable("t/q", slow)
        asking = asyncio.ensure_future(b.query("t/q", timeout=5))
        await started.wait()
        await a.close()
        assert await asking == []

    asyncio.run(scenario())


@pytest.mark.parametrize("key", ["t//x", "/t", "t/", "t/x*", "t/**/**", "t/$*", "t#"])
def test_a_key_zenoh_refuses_is_refused(key: str) -> None:
    async def scenario() -> None:
        bus = MemoryNetwork().open()
        for declare in (bus.subscribe, bus.declare_token, lambda k: bus.publish(k, b"")):
            with pytest.raises(ValueError):
                declare(key)
        with pytest.raises(ValueError):
            await bus.query(key)

    asyncio.run(scenario())


def test_the_kind_of_a_remote_error_is_its_type_name() -> None:
    async def scenario() -> None:
        async with MemoryNetwork().open() as bus:

            async def handler(_key: str, payload: bytes) -> bytes:
                if payload == b"schema":
                    raise SchemaError("field x: bad")
                raise ValueError("v")

            bus.queryable("t/q", handler)
            with pytest.raises(RemoteError) as schema:
                await bus.query_one("t/q", b"schema", timeout=1)
            with pytest.raises(RemoteError) as internal:
                await bus.query_one("t/q", b"other", timeout=1)
            assert (schema.value.kind, internal.value.kind) == ("SchemaError", "InternalError")

    asyncio.run(scenario())
