"""Bus faults: connect timeouts, stale unix sockets, clients across a router restart."""

from __future__ import annotations

import asyncio
import contextlib
import os
import selectors
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from commcp_apps.launcher import socket_dir
from commcp_runtime.bus import Bus, BusConfig, Subscription
from commcp_runtime.config import load_config
from commcp_runtime.errors import BusError, CommCPError
from tests.conftest import ROOT, Children


@pytest.fixture
def short_dir() -> Iterator[Path]:
    """A temp dir with a short path: a unix socket path must stay under 108 bytes."""
    with socket_dir() as path:
        yield path


@contextlib.contextmanager
def dead_tcp_endpoint() -> Iterator[str]:
    """A loopback port nothing listens on: bound by the test and never listened on, so
    connections are refused and no other process can take it meanwhile."""
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        yield f"tcp/127.0.0.1:{sock.getsockname()[1]}"


def read_until(proc: subprocess.Popen[bytes], needle: str, timeout: float) -> list[str]:
    """The stderr lines of ``proc`` up to the first holding ``needle`` (fails otherwise)."""
    assert proc.stderr is not None
    lines: list[str] = []
    deadline = time.monotonic() + timeout
    with selectors.DefaultSelector() as sel:
        sel.register(proc.stderr, selectors.EVENT_READ)
        while time.monotonic() < deadline:
            if not sel.select(timeout=max(0.0, deadline - time.monotonic())):
                break
            line = proc.stderr.readline().decode(errors="replace")
            if not line:
                break
            lines.append(line.rstrip())
            if needle in line:
                return lines
    raise AssertionError(f"no {needle!r} within {timeout} s; stderr: {lines}")


# --- connect timeout ----------------------------------------------------------------------


@pytest.mark.parametrize("kind", ["tcp", "unixsock"])
def test_connecting_to_nothing_fails_within_the_timeout_naming_the_endpoint(kind: str, short_dir: Path) -> None:
    with contextlib.ExitStack() as stack:
        endpoint = (
            stack.enter_context(dead_tcp_endpoint()) if kind == "tcp" else f"unixsock-stream/{short_dir}/none.sock"
        )

        async def scenario() -> None:
            await Bus.open(BusConfig(connect=(endpoint,), connect_timeout_s=1.0))

        start = time.perf_counter()
        with pytest.raises(BusError) as info:
            asyncio.run(scenario())
        elapsed = time.perf_counter() - start
    message = str(info.value)
    assert 0.9 < elapsed < 4.0, elapsed
    assert endpoint in message and "bus.connect_timeout_s" in message and "\n" not in message


def test_a_client_fails_within_the_timeout_too() -> None:
    with dead_tcp_endpoint() as endpoint:
        start = time.perf_counter()
        with pytest.raises(BusError, match="cannot connect to"):
            asyncio.run(Bus.open(BusConfig(mode="client", connect=(endpoint,), connect_timeout_s=1.0)))
        assert time.perf_counter() - start < 4.0


def test_a_peer_started_before_its_hub_waits_for_it(short_dir: Path) -> None:
    """The hub starts listening 1.5 s after the peer began to connect: the peer's open
    waits for it (within the timeout) and the two then talk."""
    endpoint = f"unixsock-stream/{short_dir}/hub.sock"

    async def scenario() -> float:
        start = time.perf_counter()
        joining = asyncio.ensure_future(Bus.open(BusConfig(connect=(endpoint,), connect_timeout_s=10.0)))
        await asyncio.sleep(1.5)
        assert not joining.done()
        async with await Bus.open(BusConfig(listen=(endpoint,))) as hub, await joining as peer:
            waited = time.perf_counter() - start
            sub = hub.subscribe("t/x")
            await publish_until_received(peer, sub, within=5.0)
        return waited

    waited = asyncio.run(scenario())
    assert 1.5 <= waited < 5.0, waited


def test_no_limit_opens_a_peer_at_once_and_it_connects_later(endpoint: str) -> None:

    async def scenario() -> None:
        start = time.perf_counter()
        async with await Bus.open(BusConfig(connect=(endpoint,), connect_timeout_s=0)) as peer:
            assert time.perf_counter() - start < 3.0
            async with await Bus.open(BusConfig(listen=(endpoint,))) as hub:
                await publish_until_received(peer, hub.subscribe("t/x"), within=5.0)

    asyncio.run(scenario())


def test_connect_timeout_is_a_bus_config_key() -> None:
    assert load_config().bus.connect_timeout_s == 10.0
    cfg = load_config(None, ["bus.connect_timeout_s=2.5"])
    assert cfg.bus.connect_timeout_s == 2.5 and isinstance(cfg.bus, BusConfig)
    with pytest.raises(CommCPError, match=r"bus\.connect_timeout_s"):
        load_config(None, ["bus.connect_timeout_s=-1"])
    with pytest.raises(CommCPError, match=r"bus\.connect_timeout_s"):
        BusConfig(connect_timeout_s=float("nan"))


AGENT = [sys.executable, "-m", "commcp_apps", "agent", "--robot", "r0"]


def test_the_cli_fails_on_an_endpoint_where_nothing_listens() -> None:
    """``commcp agent --connect`` at nothing: one line naming the endpoint, exit code 2,
    within its connect timeout (2 s here; 10 s by default) plus start-up."""
    with dead_tcp_endpoint() as endpoint:
        start = time.perf_counter()
        done = subprocess.run(
            [*AGENT, "--connect", endpoint, "--bus.connect_timeout_s=2"],
            cwd=ROOT,
            capture_output=True,
            text=True,
            timeout=60,
        )
        elapsed = time.perf_counter() - start
    errors = [line for line in done.stderr.strip().splitlines() if " I " not in line]  # info lines aside
    assert done.returncode == 2, done.stderr
    assert len(errors) == 1 and endpoint in errors[0] and "Traceback" not in done.stderr, errors
    assert 2.0 <= elapsed < 12.0, elapsed


def test_a_process_stopped_while_it_waits_to_connect_exits_at_once(children: Children, short_dir: Path) -> None:
    proc = children.start("-m", "tests.commcp_runtime.bus_connecting", f"unixsock-stream/{short_dir}/none.sock")
    assert proc.stdout is not None and proc.stdout.readline().strip() == b"CONNECTING"
    time.sleep(1.0)  # well inside its 10 s connect wait
    assert proc.poll() is None
    start = time.perf_counter()
    proc.send_signal(signal.SIGINT)
    assert proc.wait(timeout=10) == 0
    assert time.perf_counter() - start < 2.0


# --- unix sockets -------------------------------------------------------------------------


def test_a_stale_unix_socket_is_replaced_and_a_live_one_refused(short_dir: Path) -> None:
    path = short_dir / "s.sock"
    with socket.socket(socket.AF_UNIX) as sock:  # a socket file that nothing accepts on
        sock.bind(str(path))
    assert path.exists()
    endpoint = f"unixsock-stream/{path}"

    async def scenario() -> None:
        async with await Bus.open(BusConfig(listen=(endpoint,))) as first:
            with pytest.raises(BusError, match="another process listens"):
                await Bus.open(BusConfig(listen=(endpoint,)))
            async with await Bus.open(BusConfig(connect=(endpoint,), connect_timeout_s=5.0)) as peer:
                await publish_until_received(peer, first.subscribe("t/x"), within=5.0)

    asyncio.run(scenario())


def test_a_file_in_the_way_of_a_unix_socket_is_refused(short_dir: Path) -> None:
    path = short_dir / "plain"
    path.write_text("not a socket")
    with pytest.raises(BusError, match="exists and is not a socket"):
        asyncio.run(Bus.open(BusConfig(listen=(f"unixsock-stream/{path}",))))
    assert path.read_text() == "not a socket"


def test_a_unix_socket_path_too_long_is_refused() -> None:
    with pytest.raises(CommCPError, match="unix socket path"):
        BusConfig(connect=("unixsock-stream//tmp/" + "x" * 120,))


# --- router restart -----------------------------------------------------------------------


async def publish_until_received(bus: Bus, sub: Subscription, within: float, tag: str = "x") -> float:
    """Publish ``<tag><i>`` every 50 ms until ``sub`` receives one; seconds taken."""
    start = time.perf_counter()
    i = 0
    while time.perf_counter() - start < within:
        bus.publish("t/x", f"{tag}{i}".encode())
        i += 1
        deadline = time.perf_counter() + 0.05
        while (left := deadline - time.perf_counter()) > 0:
            try:
                sample = await sub.get(timeout=left)
            except TimeoutError:
                break
            if sample.payload.startswith(tag.encode()):
                return time.perf_counter() - start
    raise AssertionError(f"no publication came through within {within} s")


async def query_until_answered(bus: Bus, within: float) -> float:
    start = time.perf_counter()
    while time.perf_counter() - start < within:
        replies = await bus.query("t/q", b"ping", timeout=0.3)
        if any(r.ok and r.payload == b"pong" for r in replies):
            return time.perf_counter() - start
        await asyncio.sleep(0.05)
    raise AssertionError(f"no query answered within {within} s")


def start_router(children: Children, endpoint: str) -> tuple[subprocess.Popen[bytes], list[str]]:
    proc = children.start("-m", "commcp_apps", "router", "--listen", endpoint)
    return proc, read_until(proc, "listening on", timeout=30)


@pytest.mark.parametrize("extra_down_s", [0.0, 6.0])
def test_clients_reconnect_to_a_restarted_router(children: Children, short_dir: Path, extra_down_s: float) -> None:
    """Two client sessions through a router on a unix socket; the router is killed (-9,
    its socket file stays) and started again on the same endpoint, at once or after a
    longer outage (the clients' retry period has grown to its 1 s cap by then):
    publications, queries and liveliness flow again within 5 s of the new router listening."""
    sock = short_dir / "router.sock"
    endpoint = f"unixsock-stream/{sock}"
    router, _ = start_router(children, endpoint)
    client = BusConfig(mode="client", connect=(endpoint,), connect_timeout_s=10.0)

    async def scenario() -> dict[str, float]:
        async with await Bus.open(client) as a, await Bus.open(client) as b:
            sub = b.subscribe("t/x")

            async def pong(_key: str, _payload: bytes) -> bytes:
                return b"pong"

            b.queryable("t/q", pong)
            b.declare_token("t/alive/b")
            members = a.watch_members("t/alive/*")
            await publish_until_received(a, sub, within=5.0, tag="before")
            await query_until_answered(a, within=5.0)
            await members.wait_until(lambda m: bool(m), timeout=5.0)

            os.killpg(router.pid, signal.SIGKILL)
            router.wait(timeout=5)
            killed = time.perf_counter()
            assert sock.exists(), "the killed router's socket file should remain"
            await members.wait_until(lambda m: not m, timeout=15.0, what="the token to vanish")
            await asyncio.sleep(extra_down_s)
            spawned = time.perf_counter()
            _, log_lines = await asyncio.to_thread(start_router, children, endpoint)
            assert any("removed the stale unix socket" in line for line in log_lines), log_lines
            listening = time.perf_counter()
            await publish_until_received(a, sub, within=5.0, tag="after")
            flowing = time.perf_counter()
            await query_until_answered(a, within=5.0 - (time.perf_counter() - listening))
            await members.wait_until(
                lambda m: bool(m), timeout=5.0 - (time.perf_counter() - listening), what="the token to come back"
            )
            back = time.perf_counter()
            return {
                "down_s": spawned - killed,
                "startup_s": listening - spawned,
                "publication_s": flowing - spawned,
                "all_s": back - spawned,
                "after_listening_s": back - listening,
            }

    figures = asyncio.run(scenario())
    print(
        f"router restart after {figures['down_s']:.2f} s down: new router logged 'listening' "
        f"{figures['startup_s']:.2f} s after its start; publications flowed {figures['publication_s']:.2f} s, "
        f"query and liveliness {figures['all_s']:.2f} s after its start"
    )
    assert figures["after_listening_s"] < 5.0
