"""An asyncio wrapper over one Zenoh session per process.

Zenoh calls back on its own threads; every callback here hands its data to the event loop
with ``call_soon_threadsafe`` and is a no-op once the loop or the bus is closed, so no
callback ever runs into a closed loop. :meth:`Bus.close` undeclares everything it declared
and then closes the session, so the interpreter never hangs at exit.

Subscriptions have bounded queues; when one is full the **oldest** sample is dropped and
counted (``Subscription.dropped``): a slow consumer sees the newest data, the network and
the other subscribers never wait for it.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import os
import socket
import stat
import threading
from collections.abc import AsyncIterator, Awaitable, Callable
from dataclasses import dataclass, field
from typing import Any

import zenoh

from commcp_runtime.config import BusSection
from commcp_runtime.errors import BusError, CommCPError

log = logging.getLogger(__name__)

QueryHandler = Callable[[str, bytes], Awaitable[bytes]]


# Zenoh retries a connect endpoint it could not reach, or whose link broke, after 250 ms,
# doubling up to 1 s: a restarted router or hub is found again within about a second.
CONNECT_RETRY = "{period_init_ms: 250, period_max_ms: 1000, period_increase_factor: 2}"
UNIXSOCK = "unixsock-stream/"
UNIX_PATH_MAX = 107  # bytes of a unix socket path (sun_path holds 108 with the final NUL)


@dataclass(frozen=True)
class BusConfig:
    """How a process joins the Zenoh network.

    Default: peer mode, listening on a free loopback port, multicast scouting off; peers
    find each other through the endpoints in ``connect`` (and Zenoh's gossip).

    ``connect_timeout_s``: a peer or client with ``connect`` endpoints waits in
    :meth:`Bus.open` until it reaches every one of them, and fails after this long with a
    BusError naming them; 0 waits without limit (a peer then opens at once and goes on
    trying in the background, a client waits for its router). A router never waits: routers
    may start in any order. Once connected, a broken link is retried every second at most.

    ``shared_memory=False`` turns Zenoh's shared-memory transport off for this session, so
    same-host peers send it their payloads over the socket. Long-lived processes that
    receive large payloads from short-lived peers (inference workers) need this: Zenoh
    1.10 keeps every sender's shared-memory segment mapped in the receiver for the
    receiver's lifetime, about 17 MB and 2 descriptors per sending process.
    """

    mode: str = "peer"
    listen: tuple[str, ...] = ("tcp/127.0.0.1:0",)
    connect: tuple[str, ...] = ()
    multicast: bool = False
    connect_timeout_s: float = 10.0
    shared_memory: bool = True

    def __post_init__(self) -> None:
        if self.mode not in ("peer", "client", "router"):
            raise CommCPError(f"bus mode must be peer, client or router, got {self.mode!r}")
        for endpoint in (*self.listen, *self.connect):
            if "/" not in endpoint:
                raise CommCPError(f"endpoint {endpoint!r} must look like tcp/127.0.0.1:7447")
            path = unix_socket_path(endpoint)
            if path is not None and not 0 < len(os.fsencode(path)) <= UNIX_PATH_MAX:
                raise CommCPError(
                    f"endpoint {endpoint!r}: a unix socket path must have 1 to "
                    f"{UNIX_PATH_MAX} bytes, this one has {len(os.fsencode(path))}"
                )
        if self.mode == "client" and not self.connect:
            raise CommCPError("client mode needs at least one --connect endpoint")
        if not (math.isfinite(self.connect_timeout_s) and self.connect_timeout_s >= 0):
            raise CommCPError(f"bus connect timeout must be >= 0 s, got {self.connect_timeout_s}")

    @classmethod
    def from_section(cls, section: BusSection) -> BusConfig:
        """The bus of a run's configuration (``[bus]``)."""
        return cls(
            mode=section.mode,
            listen=section.listen,
            connect=section.connect,
            connect_timeout_s=section.connect_timeout_s,
        )

    @property
    def waits_for_connect(self) -> bool:
        """Whether :meth:`Bus.open` fails when a connect endpoint stays unreachable."""
        return bool(self.connect) and self.mode != "router" and self.connect_timeout_s > 0

    def to_zenoh(self) -> zenoh.Config:
        conf = zenoh.Config()
        conf.insert_json5("mode", f'"{self.mode}"')
        if self.mode != "client":
            conf.insert_json5("listen/endpoints", _json_list(self.listen))
        conf.insert_json5("connect/endpoints", _json_list(self.connect))
        if self.waits_for_connect:
            conf.insert_json5("connect/timeout_ms", str(max(1, round(self.connect_timeout_s * 1000))))
            conf.insert_json5("connect/exit_on_failure", "true")
        else:  # keep trying in the background (peer, router) or wait for the router (client)
            conf.insert_json5("connect/timeout_ms", "-1")
            conf.insert_json5("connect/exit_on_failure", "false")
        conf.insert_json5("connect/retry", CONNECT_RETRY)
        conf.insert_json5("scouting/multicast/enabled", "true" if self.multicast else "false")
        if not self.shared_memory:
            conf.insert_json5("transport/shared_memory/enabled", "false")
        return conf


def unix_socket_path(endpoint: str) -> str | None:
    """The file of a ``unixsock-stream/<path>`` endpoint (None for other protocols)."""
    if not endpoint.startswith(UNIXSOCK):
        return None
    return endpoint[len(UNIXSOCK) :].split("#", 1)[0].split("?", 1)[0]


def clear_stale_socket(endpoint: str) -> None:
    """Before listening on a unix socket: remove its file if it is a socket nothing accepts
    on (left by a process that was killed), refuse if something does or it is no socket."""
    path = unix_socket_path(endpoint)
    if path is None or not os.path.lexists(path):
        return
    if not stat.S_ISSOCK(os.lstat(path).st_mode):
        raise BusError(f"cannot listen on {endpoint}: {path} exists and is not a socket")
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as probe:
        probe.settimeout(1.0)
        try:
            probe.connect(path)
        except (ConnectionRefusedError, FileNotFoundError):
            with contextlib.suppress(FileNotFoundError):
                os.unlink(path)
            log.info("removed the stale unix socket %s", path)
            return
        except OSError as exc:
            raise BusError(f"cannot listen on {endpoint}: {path}: {exc.strerror or exc}") from None
    raise BusError(f"cannot listen on {endpoint}: another process listens on {path}")


def _json_list(values: tuple[str, ...]) -> str:
    return "[" + ",".join(f'"{v}"' for v in values) + "]"


@dataclass(frozen=True)
class Sample:
    key: str
    payload: bytes


@dataclass(frozen=True)
class Reply:
    """One reply to a query: ``payload`` on success, ``error`` text otherwise."""

    key: str
    payload: bytes
    error: str = ""

    @property
    def ok(self) -> bool:
        return not self.error


@dataclass(frozen=True)
class MemberEvent:
    key: str
    joined: bool


class Subscription:
    """A bounded async stream of samples (drop-oldest when full)."""

    def __init__(self, bus: Bus, maxsize: int) -> None:
        self._bus = bus
        self._queue: asyncio.Queue[Sample] = asyncio.Queue(maxsize=maxsize)
        self.dropped = 0
        self._handle: Any = None

    def _push(self, sample: Sample) -> None:
        if self._queue.full():
            self._queue.get_nowait()
            self.dropped += 1
        self._queue.put_nowait(sample)

    async def get(self, timeout: float | None = None) -> Sample:
        return await asyncio.wait_for(self._queue.get(), timeout)

    def get_nowait(self) -> Sample | None:
        try:
            return self._queue.get_nowait()
        except asyncio.QueueEmpty:
            return None

    def __aiter__(self) -> AsyncIterator[Sample]:
        return self._iterate()

    async def _iterate(self) -> AsyncIterator[Sample]:
        while True:
            yield await self._queue.get()

    def close(self) -> None:
        self._bus._undeclare(self._handle)


@dataclass
class Bus:
    """One process' Zenoh session, driven from an asyncio loop."""

    session: Any
    loop: asyncio.AbstractEventLoop
    _declared: list[Any] = field(default_factory=list)
    _closed: bool = False

    @classmethod
    async def open(cls, config: BusConfig | None = None) -> Bus:
        """Open the session; BusError (one line, naming the endpoints) when it cannot listen,
        or cannot reach its connect endpoints within ``config.connect_timeout_s``."""
        config = config or BusConfig()
        if config.mode != "client":
            for endpoint in config.listen:
                clear_stale_socket(endpoint)
        opening = _Opening(config.to_zenoh(), asyncio.get_running_loop())
        try:
            session = await opening.wait()
        except asyncio.CancelledError:
            # Stopped while the session was opening (a signal during start-up, perhaps while
            # it waits for its connect endpoints): leave the open to its daemon thread, which
            # closes the session if it still opens, so the process exits at once.
            opening.abandon()
            raise
        except Exception as exc:  # zenoh raises its own ZError on bad endpoints / ports
            raise BusError(_open_error(config, exc)) from None
        return cls(session=session, loop=asyncio.get_running_loop())

    async def __aenter__(self) -> Bus:
        return self

    async def __aexit__(self, *_exc: object) -> None:
        await self.close()

    @property
    def closed(self) -> bool:
        return self._closed

    def zid(self) -> str:
        return str(self.session.info.zid())

    # --- delivering into the loop ---------------------------------------------------------

    def _deliver(self, fn: Callable[..., Any], *args: Any) -> None:
        """Run ``fn(*args)`` on the loop from any thread; silently skipped once closed."""
        if self._closed or self.loop.is_closed():
            return
        with contextlib.suppress(RuntimeError):  # loop closed between the check and the call
            self.loop.call_soon_threadsafe(self._guarded, fn, args)

    def _guarded(self, fn: Callable[..., Any], args: tuple[Any, ...]) -> None:
        if not self._closed:
            fn(*args)

    def _track(self, handle: Any) -> Any:
        self._declared.append(handle)
        return handle

    def _undeclare(self, handle: Any) -> None:
        if handle in self._declared:
            self._declared.remove(handle)
            with contextlib.suppress(Exception):
                handle.undeclare()

    # --- publish / subscribe --------------------------------------------------------------

    def publish(self, key: str, payload: bytes, encoding: str | None = None, lossy: bool = False) -> None:
        """Publish ``payload``. By default congestion blocks the sender instead of dropping
        the sample (Zenoh's default for puts is to drop): the protocol's messages must all
        arrive. ``lossy=True`` is for high-rate data where the newest sample is enough."""
        if self._closed:
            raise BusError(f"publish on {key}: bus is closed")
        control = zenoh.CongestionControl.DROP if lossy else zenoh.CongestionControl.BLOCK
        self.session.put(key, payload, encoding=encoding, congestion_control=control)

    def subscribe(self, key: str, maxsize: int = 1024) -> Subscription:
        sub = Subscription(self, maxsize)

        def on_sample(sample: Any) -> None:
            self._deliver(sub._push, Sample(str(sample.key_expr), sample.payload.to_bytes()))

        sub._handle = self._track(self.session.declare_subscriber(key, on_sample))
        return sub

    def subscribe_callback(self, key: str, callback: Callable[[Sample], None]) -> Any:
        """Call ``callback(sample)`` on the loop for each sample; returns a handle to close."""

        def on_sample(sample: Any) -> None:
            self._deliver(callback, Sample(str(sample.key_expr), sample.payload.to_bytes()))

        return self._track(self.session.declare_subscriber(key, on_sample))

    # --- queries --------------------------------------------------------------------------

    def queryable(self, key: str, handler: QueryHandler) -> Any:
        """Serve ``key``: ``handler(key, payload)`` runs on the loop; its bytes are the reply.

        A handler that raises CommCPError replies with an error carrying its message; the
        queryable keeps serving.
        """

        def on_query(query: Any) -> None:
            if self._closed or self.loop.is_closed():
                query.drop()
                return
            payload = query.payload.to_bytes() if query.payload is not None else b""
            try:
                asyncio.run_coroutine_threadsafe(self._answer(query, key, handler, payload), self.loop)
            except RuntimeError:
                query.drop()

        return self._track(self.session.declare_queryable(key, on_query))

    async def _answer(self, query: Any, key: str, handler: QueryHandler, payload: bytes) -> None:
        try:
            reply = await handler(str(query.key_expr), payload)
            if not self._closed:
                query.reply(str(query.key_expr), reply)
        except CommCPError as exc:
            if not self._closed:
                query.reply_err(f"{type(exc).__name__}: {exc}".encode())
        except Exception as exc:
            log.exception("queryable %s failed", key)
            if not self._closed:
                query.reply_err(f"internal error: {type(exc).__name__}: {exc}".encode())
        finally:
            query.drop()

    async def query(self, key: str, payload: bytes = b"", timeout: float = 10.0, fan_out: bool = False) -> list[Reply]:
        """Send a query and collect its replies (all replicas when ``fan_out``).

        Without ``fan_out`` the query ends at its first reply: it does not wait for the
        query's completion, which needs a final message from every peer the query went
        to (a peer that never sends one would hold a served query until its timeout).
        Replies are not consolidated, so each is delivered as it arrives.
        """
        if self._closed:
            raise BusError(f"query {key}: bus is closed")
        done: asyncio.Future[None] = self.loop.create_future()
        replies: list[Reply] = []

        def finish() -> None:
            if not done.done():
                done.set_result(None)

        def collect(reply: Reply) -> None:
            if done.done():
                return  # after the first reply of a single-answer query
            replies.append(reply)
            if not fan_out:
                finish()

        def on_reply(reply: Any) -> None:
            self._deliver(collect, _convert_reply(reply))

        def on_done() -> None:
            self._deliver(finish)

        kwargs: dict[str, Any] = {"payload": payload, "timeout": timeout, "consolidation": zenoh.ConsolidationMode.NONE}
        if fan_out:
            kwargs["target"] = zenoh.QueryTarget.ALL
        # indirect=False: the two callbacks only hand over to the loop, so they run on Zenoh's
        # own thread; the default starts a Python thread per query (about 1 ms of CPU each).
        self.session.get(key, zenoh.handlers.Callback(on_reply, on_done, indirect=False), **kwargs)
        try:
            await asyncio.wait_for(done, timeout + 1.0)
        except TimeoutError:
            raise BusError(f"query {key}: no completion within {timeout + 1.0:.1f} s") from None
        await asyncio.sleep(0)  # let replies scheduled before completion land
        return replies

    async def query_one(self, key: str, payload: bytes = b"", timeout: float = 10.0) -> bytes:
        """A query expecting one successful reply; raises BusError otherwise."""
        started = self.loop.time()
        replies = await self.query(key, payload, timeout)
        for reply in replies:
            if reply.ok:
                return reply.payload
        if replies:
            raise BusError(f"query {key}: {replies[0].error}")
        if self.loop.time() - started < 0.9 * timeout:  # the query ended early: nothing serves the key
            raise BusError(f"query {key}: no reply (nothing serves it now; is its server running?)")
        raise BusError(f"query {key}: no reply within {timeout:.1f} s (is its server running?)")

    # --- liveliness -----------------------------------------------------------------------

    def declare_token(self, key: str) -> Any:
        return self._track(self.session.liveliness().declare_token(key))

    def watch_members(self, key: str, maxsize: int = 1024) -> MembershipWatcher:
        watcher = MembershipWatcher(maxsize)

        def on_sample(sample: Any) -> None:
            joined = sample.kind == zenoh.SampleKind.PUT
            self._deliver(watcher._update, MemberEvent(str(sample.key_expr), joined))

        watcher._handle = self._track(self.session.liveliness().declare_subscriber(key, on_sample, history=True))
        return watcher

    async def wait_for_member(self, key: str, timeout: float) -> None:
        """Wait until a liveliness token matching ``key`` exists (a server is up)."""
        watcher = self.watch_members(key)
        try:
            await watcher.wait_until(lambda members: bool(members), timeout, what=key)
        finally:
            self._undeclare(watcher._handle)

    # --- shutdown -------------------------------------------------------------------------

    async def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        for handle in reversed(self._declared):
            with contextlib.suppress(Exception):
                handle.undeclare()
        self._declared.clear()
        with contextlib.suppress(Exception):
            await asyncio.to_thread(self.session.close)


class _Opening:
    """``zenoh.open`` on a daemon thread (it may wait up to the connect timeout), so that a
    process stopped meanwhile neither waits for it nor leaks the session."""

    def __init__(self, conf: zenoh.Config, loop: asyncio.AbstractEventLoop) -> None:
        self._loop = loop
        self._done: asyncio.Future[None] = loop.create_future()
        self._lock = threading.Lock()
        self._session: Any = None
        self._error: Exception | None = None
        self._finished = self._abandoned = False
        threading.Thread(target=self._run, args=(conf,), name="zenoh-open", daemon=True).start()

    def _run(self, conf: zenoh.Config) -> None:
        session, error = None, None
        try:
            session = zenoh.open(conf)
        except Exception as exc:
            error = exc
        with self._lock:
            self._session, self._error, self._finished = session, error, True
            abandoned = self._abandoned
        if abandoned:
            _close_quietly(session)
            return
        with contextlib.suppress(RuntimeError):  # the loop closed meanwhile
            self._loop.call_soon_threadsafe(self._wake)

    def _wake(self) -> None:
        if not self._done.done():
            self._done.set_result(None)

    async def wait(self) -> Any:
        await asyncio.shield(self._done)
        if self._error is not None:
            raise self._error
        return self._session

    def abandon(self) -> None:
        with self._lock:
            self._abandoned = True
            session = self._session if self._finished else None
        _close_quietly(session)


def _close_quietly(session: Any) -> None:
    if session is not None:
        with contextlib.suppress(Exception):
            session.close()


def _open_error(config: BusConfig, exc: Exception) -> str:
    """One line for a failed ``zenoh.open``, naming the endpoints."""
    text = " ".join(str(exc).split())
    text = text.split(" at /", 1)[0]  # Zenoh appends the Rust source location
    if config.waits_for_connect and "Unable to connect" in text:
        return (
            f"cannot connect to {', '.join(config.connect)}: nothing answered within "
            f"{config.connect_timeout_s:g} s (bus.connect_timeout_s); is the process that "
            f"listens there running?"
        )
    endpoints = (
        f"listen {', '.join(config.listen)}; " if config.mode != "client" else ""
    ) + f"connect {', '.join(config.connect) or '-'}"
    return f"cannot open a Zenoh session ({config.mode}, {endpoints}): {text}"


def _convert_reply(reply: Any) -> Reply:
    if reply.ok is not None:
        return Reply(str(reply.ok.key_expr), reply.ok.payload.to_bytes())
    err = reply.err
    text = err.payload.to_bytes().decode("utf-8", "replace") if err is not None else "error"
    return Reply("", b"", text or "error")


class MembershipWatcher:
    """The live set of liveliness tokens under a key, with join / leave events."""

    def __init__(self, maxsize: int) -> None:
        self.members: set[str] = set()
        self.events: asyncio.Queue[MemberEvent] = asyncio.Queue(maxsize=maxsize)
        self._changed = asyncio.Event()
        self._handle: Any = None

    def _update(self, event: MemberEvent) -> None:
        if event.joined:
            self.members.add(event.key)
        else:
            self.members.discard(event.key)
        if self.events.full():
            self.events.get_nowait()
        self.events.put_nowait(event)
        self._changed.set()

    async def wait_until(self, predicate: Callable[[set[str]], bool], timeout: float, what: str = "members") -> None:
        async def _wait() -> None:
            while not predicate(self.members):
                self._changed.clear()
                await self._changed.wait()

        try:
            await asyncio.wait_for(_wait(), timeout)
        except TimeoutError:
            raise BusError(f"timed out after {timeout:.1f} s waiting for {what}") from None
