"""The queries of :class:`~tests.fakes.memory_bus.MemoryBus`, as the real bus' (its
replies, its error texts), and ``query_one`` with the typed errors of
:mod:`commcp_runtime.errors`:

* :class:`~commcp_runtime.errors.NoResponder`: nothing serves the key (the query ends at
  once with no reply);
* :class:`~commcp_runtime.errors.BusTimeout`: a queryable did not answer within the timeout
  (Zenoh's error reply ``Timeout``);
* :class:`~commcp_runtime.errors.RemoteError`: the handler raised; ``kind`` is its type's
  name (``SchemaError``; for an error that is no CommCPError, its type too, the reply
  saying ``internal error: ...``).
"""

from __future__ import annotations

import asyncio
import logging
from typing import TYPE_CHECKING, Any

from commcp_runtime.bus import QueryHandler, Reply
from commcp_runtime.bus.queries import _Replies
from commcp_runtime.errors import BusError, BusTimeout, CommCPError, NoResponder, RemoteError
from tests.fakes.keyexpr import check

if TYPE_CHECKING:
    from tests.fakes.memory_bus import Declared, MemoryNetwork

log = logging.getLogger("tests.fakes.memory_bus")

TIMEOUT = "Timeout"  # Zenoh's error reply to a query its queryables did not answer in time
INTERNAL = "internal error: "


def remote_kind(error: str) -> str:
    """The type name an error reply starts with (``SchemaError: ...``,
    ``internal error: ValueError: ...``); "" when it names none."""
    head = error.removeprefix(INTERNAL).split(": ", 1)[0]
    return head if head.isidentifier() else ""


class MemoryQueries:
    """Queryables and queries over a :class:`~tests.fakes.memory_bus.MemoryNetwork`."""

    network: MemoryNetwork
    loop: asyncio.AbstractEventLoop
    _closed: bool

    def _track(self, kind: str, key: str, target: Any = None) -> Declared:
        raise NotImplementedError  # MemoryBus's

    def _deliver(self, fn: Any, *args: Any) -> None:
        raise NotImplementedError  # MemoryBus's

    def queryable(self, key: str, handler: QueryHandler) -> Any:
        """Serve ``key``: ``handler(query_key, payload)`` runs on this bus' loop."""
        return self._track("queryable", key, handler)

    async def _answer(self, handler: QueryHandler, key: str, payload: bytes) -> Reply | None:
        """The reply to one query, as the real bus makes it; None once this bus is closed."""
        try:
            reply = Reply(key, bytes(await handler(key, payload)))
        except CommCPError as exc:
            reply = Reply("", b"", f"{type(exc).__name__}: {exc}")
        except Exception as exc:
            log.exception("queryable %s failed", key)
            reply = Reply("", b"", f"{INTERNAL}{type(exc).__name__}: {exc}")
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
            asyncio.gather(*asked).add_done_callback(lambda _: self._deliver(replies.finish))
        else:
            self._deliver(replies.finish)
        try:
            await asyncio.wait_for(asyncio.shield(replies.done), timeout)
        except TimeoutError:
            replies.collect(Reply("", b"", TIMEOUT))
            replies.finish()
        await asyncio.sleep(0)  # let replies scheduled before completion land
        return replies.replies

    async def query_one(self, key: str, payload: bytes = b"", timeout: float = 10.0) -> bytes:
        """A query expecting one successful reply; the typed errors of the module otherwise."""
        started = self.loop.time()
        replies = await self.query(key, payload, timeout)
        for reply in replies:
            if reply.ok:
                return reply.payload
        if replies and replies[0].error != TIMEOUT:
            raise RemoteError(f"query {key}: {replies[0].error}", kind=remote_kind(replies[0].error))
        if not replies and self.loop.time() - started < 0.9 * timeout:
            raise NoResponder(f"query {key}: no reply (nothing serves it now; is its server running?)")
        raise BusTimeout(f"query {key}: no reply within {timeout:.1f} s (is its server running?)")
