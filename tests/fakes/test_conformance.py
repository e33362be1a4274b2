"""The same behavioural checks against the real bus (Zenoh sessions over a Unix socket) and
the in-memory one, so that the fake cannot drift from what it stands in for."""

from __future__ import annotations

import asyncio
import contextlib
import inspect
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field

import pytest

from commcp_runtime.bus import Bus, BusConfig
from commcp_runtime.bus.queries import TIMEOUT_KIND
from commcp_runtime.errors import BusError, BusTimeout, NoResponder, RemoteError, SchemaError
from tests.fakes import MemoryBus, MemoryNetwork

Scenario = Callable[[list[Bus], "Net"], Awaitable[None]]


@dataclass
class Net:
    """How a test opens the buses of one network, and how long declarations take to spread."""

    kind: str
    endpoint: str
    settle_s: float
    _memory: MemoryNetwork | None = field(default=None, init=False)
    _opened: int = field(default=0, init=False)

    async def open(self) -> Bus:
        self._opened += 1
        if self.kind == "memory":
            self._memory = self._memory or MemoryNetwork()
            return self._memory.open().as_bus()
        if self._opened == 1:
            return await Bus.open(BusConfig(listen=(self.endpoint,)))
        return await Bus.open(BusConfig(connect=(self.endpoint,)))

    async def settle(self) -> None:
        await asyncio.sleep(self.settle_s)

    def run(self, count: int, scenario: Scenario) -> None:
        async def main() -> None:
            async with contextlib.AsyncExitStack() as stack:
                buses = [await stack.enter_async_context(await self.open()) for _ in range(count)]
                await scenario(buses, self)

        asyncio.run(asyncio.wait_for(main(), 30))


@pytest.fixture(params=["zenoh", "memory"])
def net(request: pytest.FixtureRequest, endpoint: str) -> Net:
    return Net(request.param, endpoint, 0.5 if request.param == "zenoh" else 0.0)


async def drain(sub: object, count: int) -> list[bytes]:
    return [(await sub.get(timeout=5)).payload for _ in range(count)]  # type: ignore[attr-defined]


def test_publications_reach_the_subscribers_whose_keys_intersect(net: Net) -> None:
    async def scenario(buses: list[Bus], net: Net) -> None:
        a, b = buses
        deep, one, own = b.subscribe("t/**"), b.subscribe("t/*"), a.subscribe("t/x")
        await net.settle()
        for key, payload in (("t/x", b"1"), ("t/x/y", b"2"), ("u/x", b"3"), ("t", b"4"), ("t/x", b"5")):
            a.publish(key, payload, meta=b"m" if payload == b"5" else b"")
        assert await drain(deep, 4) == [b"1", b"2", b"4", b"5"]  # ** is also no chunk at all
        assert await drain(one, 2) == [b"1", b"5"]
        got = [await own.get(timeout=5) for _ in range(2)]  # a session hears its own publications
        assert [s.payload for s in got] == [b"1", b"5"] and [s.meta for s in got] == [b"", b"m"]
        assert all(s.key == "t/x" and s.latency_s is not None and 0 <= s.latency_s < 5 for s in got)
        await net.settle()
        assert deep.get_nowait() is None and one.get_nowait() is None

    net.run(2, scenario)


def test_a_full_subscription_drops_the_oldest_and_a_closed_one_hears_nothing(net: Net) -> None:
    async def scenario(buses: list[Bus], net: Net) -> None:
        a, b = buses
        sub, heard = b.subscribe("t/flood", maxsize=4), []
        handle = b.subscribe_callback("t/flood", lambda s: heard.append(s.payload[0]))
        await net.settle()
        for i in range(20):
            a.publish("t/flood", bytes([i]))
        await asyncio.sleep(0.5)
        got = []
        while (sample := sub.get_nowait()) is not None:
            got.append(sample.payload[0])
        assert got == [16, 17, 18, 19] and sub.dropped == 16 and heard == list(range(20))
        sub.close()
        handle.undeclare()
        await net.settle()
        a.publish("t/flood", b"\x63")
        await asyncio.sleep(0.3)
        assert sub.get_nowait() is None and heard == list(range(20))

    net.run(2, scenario)


def test_publish_refuses_a_long_meta_and_a_closed_bus(net: Net) -> None:
    async def scenario(buses: list[Bus], _net: Net) -> None:
        (a,) = buses
        with pytest.raises(BusError):
            a.publish("t/x", b"", meta=bytes(4097))
        await a.close()
        assert a.closed
        with pytest.raises(BusError):
            a.publish("t/x", b"")
        with pytest.raises(BusError):
            await a.query("t/x")

    net.run(1, scenario)


def test_queries_reach_the_queryables_whose_keys_intersect(net: Net) -> None:
    async def scenario(buses: list[Bus], net: Net) -> None:
        a, b = buses
        asked: list[str] = []

        def replier(answer: bytes) -> Callable[[str, bytes], Awaitable[bytes]]:
            async def handler(key: str, payload: bytes) -> bytes:
                asked.append(key)
                return answer + payload

            return handler

        a.queryable("t/echo/a", replier(b"A"))
        b.queryable("t/echo/*", replier(b"B"))
        await net.settle()
        assert await b.query_one("t/echo/a", b"1", timeout=5) in (b"A1", b"B1")  # the first reply
        fanned = await b.query("t/echo/a", b"2", timeout=5, fan_out=True)
        assert sorted(r.payload for r in fanned) == [b"A2", b"B2"] and all(r.ok for r in fanned)
        assert [r.key for r in fanned] == ["t/echo/a"] * 2
        assert [r.payload for r in await a.query("t/echo/z", b"3", timeout=5)] == [b"B3"]
        assert [r.payload for r in await a.query("t/*/z", b"4", timeout=5)] == [b"B4"]
        assert asked[-1] == "t/*/z"  # the handler gets the query's key expression

    net.run(2, scenario)


def served_with_errors(buses: list[Bus]) -> None:
    async def bad(_key: str, payload: bytes) -> bytes:
        if payload == b"bad":
            raise SchemaError("field x")
        if payload == b"boom":
            raise ValueError("not a CommCPError")
        return b"ok"

    async def slow(_key: str, _payload: bytes) -> bytes:
        await asyncio.sleep(5)
        return b"late"

    buses[0].queryable("t/bad", bad)
    buses[0].queryable("t/slow", slow)


async def reachable(bus: Bus, key: str = "t/bad") -> None:
    """Until ``bus`` reaches ``served_with_errors``' queryables (declarations spread in the
    background: a fixed pause is too short on a loaded machine)."""
    for _ in range(100):
        with contextlib.suppress(BusError):
            if await bus.query_one(key, b"good", timeout=1.0) == b"ok":
                return
        await asyncio.sleep(0.05)
    raise AssertionError(f"{key} never became reachable")


def test_query_errors_and_replies(net: Net) -> None:
    async def scenario(buses: list[Bus], net: Net) -> None:
        served_with_errors(buses)
        b = buses[1]
        await reachable(b)
        assert await b.query("t/nobody", timeout=2) == []
        assert [(r.ok, r.kind) for r in await b.query("t/slow", timeout=0.3)] == [(False, TIMEOUT_KIND)]
        fanned = await b.query("t/*", b"good", timeout=0.3, fan_out=True)  # t/bad answers, t/slow does not
        assert [r.payload for r in fanned if r.ok] == [b"ok"]
        # t/slow's timeout; Zenoh may add one more for a route that had not finished in time (seen
        # once in CI on two loaded cores: [ok, timeout, timeout]), never anything else.
        failed = [(r.payload, r.kind) for r in fanned if not r.ok]
        assert failed and set(failed) == {(b"", TIMEOUT_KIND)}, fanned
        assert [(r.kind, r.error) for r in await b.query("t/bad", b"bad", timeout=2)] == [("SchemaError", "field x")]
        (boom,) = await b.query("t/bad", b"boom", timeout=2)
        assert (boom.kind, boom.error) == ("InternalError", "internal error: ValueError: not a CommCPError")
        for payload in (b"bad", b"boom"):
            with pytest.raises(BusError):
                await b.query_one("t/bad", payload, timeout=2)
        assert await b.query_one("t/bad", b"good", timeout=2) == b"ok"  # it keeps serving
        loop = asyncio.get_running_loop()
        started = loop.time()
        with pytest.raises(BusError):
            await b.query_one("t/nobody", timeout=2)
        assert loop.time() - started < 1.0  # nothing serves it: the query ends at once
        with pytest.raises(BusError):
            await b.query_one("t/slow", timeout=0.3)

    net.run(2, scenario)


@pytest.mark.parametrize("net", ["zenoh", "memory"], indirect=True)
def test_query_one_raises_the_typed_errors(net: Net) -> None:
    async def scenario(buses: list[Bus], net: Net) -> None:
        served_with_errors(buses)
        b = buses[1]
        await reachable(b)
        with pytest.raises(NoResponder):
            await b.query_one("t/nobody", timeout=2)
        with pytest.raises(BusTimeout):
            await b.query_one("t/slow", timeout=0.3)
        with pytest.raises(RemoteError) as remote:
            await b.query_one("t/bad", b"bad", timeout=2)
        assert remote.value.kind == "SchemaError"

    net.run(2, scenario)


def test_liveliness_tokens_join_and_leave(net: Net) -> None:
    async def scenario(buses: list[Bus], net: Net) -> None:
        a, b, c = buses
        early = b.watch_members("t/alive/*")
        token = a.declare_token("t/alive/a")
        c.declare_token("t/alive/c/deeper")  # not one chunk under t/alive
        await b.wait_for_member("t/alive/a", timeout=5)
        late = b.watch_members("t/alive/**")  # declared already: seen too
        await late.wait_until(lambda m: m == {"t/alive/a", "t/alive/c/deeper"}, timeout=5)
        await early.wait_until(lambda m: m == {"t/alive/a"}, timeout=5)
        token.undeclare()
        await early.wait_until(lambda m: not m, timeout=5)
        events = [early.events.get_nowait() for _ in range(early.events.qsize())]
        assert [(e.key, e.joined) for e in events] == [("t/alive/a", True), ("t/alive/a", False)]
        await c.close()
        await late.wait_until(lambda m: not m, timeout=5)
        with pytest.raises(BusError):
            await b.wait_for_member("t/alive/nobody", timeout=0.3)

    net.run(3, scenario)


def test_the_memory_bus_has_the_real_bus_interface() -> None:
    """Every public member of Bus, with the same parameters, defaults and async-ness."""
    names = [n for n in dir(Bus) if not n.startswith("_") and n != "open"]
    assert names and all(hasattr(MemoryBus, n) for n in names), set(names) - set(dir(MemoryBus))
    for name in names:
        real, fake = getattr(Bus, name), getattr(MemoryBus, name)
        if isinstance(real, property):
            assert isinstance(fake, property), name
            continue
        assert inspect.signature(real) == inspect.signature(fake), name
        assert inspect.iscoroutinefunction(real) == inspect.iscoroutinefunction(fake), name
