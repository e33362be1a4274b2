"""An in-memory bus behind the interface of :class:`commcp_runtime.bus.Bus`, for tests
that need processes talking but are not about Zenoh.

Every :class:`MemoryBus` opened on one :class:`MemoryNetwork` sees the others, as the
processes of one Zenoh network do: publications reach every subscriber whose key
expression intersects theirs (tests/fakes/keyexpr.py), queries every such queryable,
liveliness watchers every such token, a bus' own declarations included. What matches
Zenoh's behaviour is checked against the real bus by tests/fakes/test_conformance.py.

As over Zenoh, delivery is never synchronous: a sample, a membership event or a reply is
handed to the receiver's event loop (``call_soon_threadsafe``) and runs there later, in
publication order, and not once the receiver is closed. What a subscription does with a
sample is the real :class:`~commcp_runtime.bus.Subscription`'s (bounded, drop-oldest,
``dropped``), and a membership watcher is the real
:class:`~commcp_runtime.bus.MembershipWatcher`. Unlike Zenoh, a declaration reaches the
other buses at once, and nothing is bounded between the network and a loop
(``overrun`` is always 0).

Its queries reply as the real bus' do, each failed :class:`~commcp_runtime.bus.Reply` with
its ``kind``; ``query_one`` raises the typed errors of :mod:`commcp_runtime.errors`:

* :class:`~commcp_runtime.errors.NoResponder`: nothing serves the key (the query ends at
  once with no reply);
* :class:`~commcp_runtime.errors.BusTimeout`: a queryable did not answer within the timeout
  (the reply Zenoh makes itself, ``kind`` ``timeout``);
* :class:`~commcp_runtime.errors.RemoteError`: the handler raised; ``kind`` is its type's
  name (``SchemaError``), or ``InternalError`` for an error that is no CommCPError.
"""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import logging
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, cast

from commcp_runtime.bus import Bus, MemberEvent, MembershipWatcher, QueryHandler, Reply, Sample, Subscription
from commcp_runtime.bus.core import BusCore
from commcp_runtime.bus.pubsub import MAX_META, _sample, _stamp
from commcp_runtime.bus.queries import TIMEOUT_KIND, _Replies, one_payload
from commcp_runtime.errors import BusError, CommCPError
from tests.fakes.keyexpr import check, intersects

log = logging.getLogger("tests.fakes.memory_bus")

TIMEOUT = "Timeout"  # the text of Zenoh's own error reply to a query not answered in time


@dataclass(eq=False)
class Declared:
    """A subscriber, queryable, liveliness token or watcher one bus declared; ``undeclare()``
    withdraws it, as a Zenoh handle's does."""

    bus: MemoryBus
    kind: str  # "subscriber", "queryable", "token" or "watcher"
    key: str
    target: Any = None  # a subscriber's callback, a queryable's handler, a watcher

    def undeclare(self) -> None:
        self.bus._undeclare(self)


class _Bytes:
    """What a Zenoh payload or attachment offers the bus: ``to_bytes()``."""

    def __init__(self, data: bytes) -> None:
        self._data = data

    def to_bytes(self) -> bytes:
        return self._data

    def __len__(self) -> int:
        return len(self._data)


@dataclass(frozen=True)
class _Raw:
    """A publication as Zenoh hands it to a subscriber, for the real bus' ``_sample``."""

    key_expr: str
    payload: _Bytes
    attachment: _Bytes


class MemoryNetwork:
    """The buses that see each other: one Zenoh network."""

    def __init__(self) -> None:
        self.buses: list[MemoryBus] = []
        self._ids = itertools.count(1)

    def open(self) -> MemoryBus:
        """A new bus on this network, driven by the running event loop (one for all its buses)."""
        loop = asyncio.get_running_loop()
        if any(bus.loop is not loop for bus in self.buses if not bus.closed):
            raise ValueError("the buses of one MemoryNetwork share one event loop")
        bus = MemoryBus(self, loop, f"{next(self._ids):032x}")
        self.buses.append(bus)
        return bus

    def declared(self, kind: str, key: str) -> list[Declared]:
        """What the open buses declared of ``kind`` whose key expressions intersect ``key``."""
        return [
            handle
            for bus in self.buses
            if not bus.closed
            for handle in bus._declared
            if handle.kind == kind and intersects(handle.key, key)
        ]

    def token_changed(self, key: str, joined: bool) -> None:
        for watcher in self.declared("watcher", key):
            watcher.bus._deliver(watcher.target._update, MemberEvent(key, joined))


class MemoryBus:
    """One process' bus on a :class:`MemoryNetwork` (see the module)."""

    def __init__(self, network: MemoryNetwork, loop: asyncio.AbstractEventLoop, zid: str) -> None:
        self.network, self.loop, self._zid = network, loop, zid
        self._declared: list[Declared] = []
        self._closed = False

    def as_bus(self) -> Bus:
        """This bus, typed as what production code takes (the interfaces are the same:
        tests/fakes/test_conformance.py compares them)."""
        return cast(Bus, self)

    @property
    def closed(self) -> bool:
        return self._closed

    @property
    def overrun(self) -> int:
        return 0

    def zid(self) -> str:
        return self._zid

    def _deliver(self, fn: Callable[..., Any], *args: Any) -> None:
        """Run ``fn(*args)`` on this bus' loop, later; skipped once closed."""
        if self._closed or self.loop.is_closed():
            return
        with contextlib.suppress(RuntimeError):  # the loop closed between the check and the call
            self.loop.call_soon_threadsafe(self._guarded, fn, args)

    def _guarded(self, fn: Callable[..., Any], args: tuple[Any, ...]) -> None:
        if not self._closed:
            fn(*args)

    def _track(self, kind: str, key: str, target: Any = None) -> Declared:
        check(key)
        handle = Declared(self, kind, key, target)
        self._declared.append(handle)
        return handle

    def _undeclare(self, handle: Any) -> None:
        if handle in self._declared:
            self._declared.remove(handle)
            if handle.kind == "token":
                self.network.token_changed(handle.key, joined=False)

    async def close(self) -> None:
        """Undeclare everything declared (the others see its tokens leave), idempotent."""
        if self._closed:
            return
        for handle in reversed(list(self._declared)):
            self._undeclare(handle)
        self._closed = True
        await asyncio.sleep(0)

    async def __aenter__(self) -> MemoryBus:
        return self

    async def __aexit__(self, *_exc: object) -> None:
        await self.close()

    def publish(
        self, key: str, payload: bytes, encoding: str | None = None, lossy: bool = False, meta: bytes = b""
    ) -> None:
        """As :meth:`Bus.publish`: ``encoding`` and ``lossy`` change nothing in memory."""
        if self._closed:
            raise BusError(f"publish on {key}: bus is closed")
        if len(meta) > MAX_META:
            raise BusError(f"publish on {key}: meta of {len(meta)} bytes, at most {MAX_META}")
        check(key)
        raw = _Raw(key, _Bytes(bytes(payload)), _Bytes(_stamp(meta)))
        for subscriber in self.network.declared("subscriber", key):
            subscriber.bus._deliver(subscriber.target, raw)

    def subscribe(self, key: str, maxsize: int = 1024) -> Subscription:
        sub = Subscription(cast(BusCore, self), maxsize)
        sub._handle = self._track("subscriber", key, lambda raw: sub._push(_sample(raw)))
        return sub

    def subscribe_callback(self, key: str, callback: Callable[[Sample], None]) -> Any:
        return self._track("subscriber", key, lambda raw: callback(_sample(raw)))

    def declare_token(self, key: str) -> Any:
        handle = self._track("token", key)
        self.network.token_changed(key, joined=True)
        return handle

    def watch_members(self, key: str, maxsize: int = 1024) -> MembershipWatcher:
        """The tokens under ``key``, those declared already first (Zenoh's ``history``)."""
        watcher = MembershipWatcher(maxsize)
        for token in self.network.declared("token", key):
            self._deliver(watcher._update, MemberEvent(token.key, True))
        watcher._handle = self._track("watcher", key, watcher)
        return watcher

    async def wait_for_member(self, key: str, timeout: float) -> None:
        """Wait until a liveliness token matching ``key`` exists (a server is up)."""
        watcher = self.watch_members(key)
        await watcher.first_member(key, timeout, lambda: self._undeclare(watcher._handle))

    def queryable(self, key: str, handler: QueryHandler) -> Any:
        """Serve ``key``: ``handler(query_key, payload)`` runs on this bus' loop."""
        return self._track("queryable", key, handler)

    async def _answer(self, handler: QueryHandler, key: str, payload: bytes) -> Reply | None:
        """The reply to one query, as the real bus makes it; None once this bus is closed."""
        try:
            reply = Reply(key, bytes(await handler(key, payload)))
        except CommCPError as exc:
            reply = Reply("", b"", str(exc)[:4096] or "error", type(exc).__name__)
        except Exception as exc:
            log.exception("queryable %s failed", key)
            reply = Reply("", b"", f"internal error: {type(exc).__name__}: {exc}"[:4096], "InternalError")
        return None if self._closed else reply

    def _ask(self, served: Declared, key: str, payload: bytes, replies: _Replies) -> asyncio.Task[None]:
        """Run ``served``'s handler (on the network's one loop); its reply goes to ``replies``."""

        async def serve() -> None:
            reply = await served.bus._answer(served.target, key, payload)
            if reply is not None:
                self._deliver(replies.collect, reply)

        return self.loop.create_task(serve())

    async def query(self, key: str, payload: bytes = b"", timeout: float = 10.0, fan_out: bool = False) -> list[Reply]:
        """As :meth:`Bus.query`: every queryable whose key intersects ``key`` is asked; the
        first reply ends it unless ``fan_out``; past ``timeout`` an error reply ``Timeout``."""
        if self._closed:
            raise BusError(f"query {key}: bus is closed")
        check(key)
        replies = _Replies(self.loop, fan_out)
        asked = [self._ask(served, key, payload, replies) for served in self.network.declared("queryable", key)]
        if asked:
            asyncio.gather(*asked).add_done_callback(lambda done: self._finished(done, replies))
        else:
            self._deliver(replies.finish)
        try:
            await asyncio.wait_for(asyncio.shield(replies.done), timeout)
        except TimeoutError:
            replies.collect(Reply("", b"", TIMEOUT, TIMEOUT_KIND))
            replies.finish()
        await asyncio.sleep(0)  # let replies scheduled before completion land
        return replies.replies

    def _finished(self, done: asyncio.Future[Any], replies: _Replies) -> None:
        """Every queryable asked is done (a handler cancelled as the loop ends is no error)."""
        if not done.cancelled():
            done.exception()
        self._deliver(replies.finish)

    async def query_one(self, key: str, payload: bytes = b"", timeout: float = 10.0) -> bytes:
        """A query expecting one successful reply; the typed errors of the module otherwise."""
        started = self.loop.time()
        replies = await self.query(key, payload, timeout)
        return one_payload(key, replies, self.loop.time() - started, timeout)
