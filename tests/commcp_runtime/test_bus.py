from __future__ import annotations

import asyncio
import os
import signal
import subprocess
import time

import pytest

from commcp_runtime.bus import Bus, BusConfig, core
from commcp_runtime.bus.core import HandOver
from commcp_runtime.errors import BusError, BusTimeout, CommCPError, NoResponder, RemoteError
from tests.conftest import Children


def start_server(children: Children, endpoint: str) -> subprocess.Popen[bytes]:
    proc = children.start("-m", "tests.commcp_runtime.bus_peer", str(endpoint))
    assert proc.stdout is not None and proc.stderr is not None  # Children.start pipes both
    line = proc.stdout.readline()
    assert line.strip() == b"READY", (line, proc.stderr.read() if proc.poll() is not None else b"")
    return proc


async def connect(endpoint: str) -> Bus:
    return await Bus.open(BusConfig(connect=(endpoint,)))


def test_two_processes_pub_sub_and_query(children: Children, endpoint: str) -> None:
    start_server(children, endpoint)

    async def scenario() -> None:
        async with await connect(endpoint) as bus:
            await bus.wait_for_member("t/alive/*", timeout=5)
            pongs = bus.subscribe("t/pong")
            await asyncio.sleep(0.3)  # let the subscription's declaration reach the server
            for i in range(5):
                bus.publish("t/ping", f"ping{i}".encode())
            samples = [await pongs.get(timeout=5) for _ in range(5)]
            assert [x.payload for x in samples] == [f"ping{i}".encode() for i in range(5)]
            # every publication carries its send time: its latency (ping, the echo, pong) is measured
            assert all(x.latency_s is not None and 0.0 <= x.latency_s < 5.0 for x in samples)
            assert await bus.query_one("t/echo", b"abc", timeout=5) == b"cba"

    asyncio.run(scenario())


def test_killed_process_leave_seen_within_a_second(children: Children, endpoint: str) -> None:
    proc = start_server(children, endpoint)

    async def scenario() -> float:
        async with await connect(endpoint) as bus:
            watcher = bus.watch_members("t/alive/*")
            await watcher.wait_until(lambda m: len(m) == 1, timeout=5)
            start = time.perf_counter()
            os.killpg(proc.pid, signal.SIGKILL)
            await watcher.wait_until(lambda m: not m, timeout=5)
            return time.perf_counter() - start

    assert asyncio.run(scenario()) < 1.0


def test_sigterm_exits_within_two_seconds(children: Children, endpoint: str) -> None:
    proc = start_server(children, endpoint)
    start = time.perf_counter()
    os.killpg(proc.pid, signal.SIGTERM)
    assert proc.wait(timeout=5) == 0
    assert time.perf_counter() - start < 2.0


def test_query_without_server_is_a_clear_error() -> None:
    async def scenario() -> None:
        async with await Bus.open() as bus:
            with pytest.raises(NoResponder, match="no reply"):
                await bus.query_one("t/nobody", b"", timeout=0.3)

    asyncio.run(scenario())


def test_queryable_error_reply_keeps_serving() -> None:
    async def scenario() -> None:
        async with await Bus.open() as bus:

            async def handler(_key: str, payload: bytes) -> bytes:
                if payload == b"bad":
                    raise CommCPError("bad request")
                return b"ok"

            bus.queryable("t/q", handler)
            with pytest.raises(RemoteError, match="bad request") as raised:
                await bus.query_one("t/q", b"bad", timeout=2)
            assert raised.value.kind == "CommCPError"
            assert await bus.query_one("t/q", b"good", timeout=2) == b"ok"

    asyncio.run(scenario())


def test_a_handler_that_never_answers_is_a_timeout() -> None:
    """Zenoh's own reply at the query's timeout (no replier) becomes a BusTimeout, while a
    server's error reply stays a RemoteError: a caller retries on the type alone."""

    async def scenario() -> None:
        async with await Bus.open() as bus:
            stalled = asyncio.Event()

            async def handler(_key: str, _payload: bytes) -> bytes:
                await stalled.wait()
                return b"late"

            bus.queryable("t/stall", handler)
            with pytest.raises(BusTimeout):
                await bus.query_one("t/stall", b"", timeout=0.3)
            stalled.set()

    asyncio.run(scenario())


def test_subscription_drops_oldest_when_full() -> None:
    async def scenario() -> None:
        async with await Bus.open() as bus:
            sub = bus.subscribe("t/flood", maxsize=4)
            await asyncio.sleep(0.1)
            for i in range(20):
                bus.publish("t/flood", bytes([i]))
            await asyncio.sleep(0.5)
            got = []
            while (s := sub.get_nowait()) is not None:
                got.append(s.payload[0])
            assert got == [16, 17, 18, 19] and sub.dropped == 16

    asyncio.run(scenario())


def test_a_loop_too_far_behind_drops_new_samples_and_counts_them(monkeypatch: pytest.MonkeyPatch) -> None:
    """What Zenoh's threads hand a callback subscription and the loop has not run yet is
    bounded (``HandOver``): past it a sample is dropped and counted (``Bus.overrun``)."""
    monkeypatch.setattr(core, "MAX_PENDING", 8)

    async def scenario() -> None:
        async with await Bus.open() as bus:
            got: list[int] = []
            bus.subscribe_callback("t/flood", lambda s: got.append(s.payload[0]))
            await asyncio.sleep(0.1)
            for i in range(20):
                bus.publish("t/flood", bytes([i]))
            time.sleep(0.3)  # the loop is busy: every sample finds it behind
            await asyncio.sleep(0.3)
            assert got == list(range(8)) and bus.overrun == 12
            bus.publish("t/flood", bytes([20]))
            await asyncio.sleep(0.3)
            assert got[-1] == 20 and bus.overrun == 12  # caught up: handed over again

    asyncio.run(scenario())


def test_the_hand_over_bounds_bytes_and_always_lets_one_sample_through(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(core, "MAX_PENDING_BYTES", 100)
    gate = HandOver()
    assert gate.admit(1000) and not gate.admit(1)
    gate.release(1000)
    assert gate.admit(60) and not gate.admit(50) and gate.admit(40)
    assert gate.dropped == 2 and (gate.samples, gate.bytes) == (2, 100)


def test_closed_bus_refuses_work_and_close_is_idempotent() -> None:
    async def scenario() -> None:
        bus = await Bus.open()
        bus.subscribe("t/x")
        await bus.close()
        await bus.close()
        with pytest.raises(BusError):
            bus.publish("t/x", b"")

    asyncio.run(scenario())


def test_bad_config_is_rejected() -> None:
    with pytest.raises(CommCPError, match="client mode"):
        BusConfig(mode="client")
    with pytest.raises(CommCPError, match="endpoint"):
        BusConfig(connect=("localhost",))


def test_sigusr1_dumps_tasks_and_threads_and_the_process_goes_on(children: Children, endpoint: str) -> None:
    proc = start_server(children, endpoint)
    os.killpg(proc.pid, signal.SIGUSR1)
    time.sleep(1.0)
    os.killpg(proc.pid, signal.SIGTERM)
    assert proc.wait(timeout=5) == 0  # the dump did not stop it; SIGTERM did, cleanly
    assert proc.stderr is not None
    err = proc.stderr.read().decode()
    assert "state dump (SIGUSR1)" in err and "task " in err and "serve (bus_peer.py:" in err
    assert "Current thread" in err or "Thread 0x" in err  # faulthandler's thread stacks


def test_a_query_ends_at_its_first_reply_not_at_the_slowest_peer(endpoint: str) -> None:
    """A peer that holds a query (here a second, slow queryable) must not hold a served one."""

    async def scenario() -> tuple[bytes, float, list[bytes]]:
        async with (
            await Bus.open(BusConfig(listen=(endpoint,))) as fast,
            await Bus.open(BusConfig(connect=(endpoint,))) as slow,
            await Bus.open(BusConfig(connect=(endpoint,))) as client,
        ):

            async def quick(_key: str, _payload: bytes) -> bytes:
                return b"fast"

            async def lazy(_key: str, _payload: bytes) -> bytes:
                await asyncio.sleep(3.0)
                return b"slow"

            fast.queryable("t/q", quick)
            slow.queryable("t/q", lazy)
            await asyncio.sleep(1.0)  # declarations spread
            start = time.perf_counter()
            first = await client.query_one("t/q", b"", timeout=10)
            took = time.perf_counter() - start
            every = await client.query("t/q", b"", timeout=10, fan_out=True)
            return first, took, sorted(r.payload for r in every)

    first, took, every = asyncio.run(scenario())
    assert first == b"fast" and took < 1.5
    assert every == [b"fast", b"slow"]  # fan-out still waits for every replica
