"""Queries and queryables: a served key answers each query with the bytes its handler
returns, or with an error reply carrying the handler's CommCPError as an
:class:`~commcp_runtime.schema.ErrorReply` (its type and message).

A failed query raises a typed error, so callers branch on the type, never on the text:
:class:`~commcp_runtime.errors.NoResponder` (nothing serves the key now),
:class:`~commcp_runtime.errors.BusTimeout` (no reply in time; an error reply that is no
:class:`~commcp_runtime.schema.ErrorReply` is Zenoh's own, sent at the query's timeout,
by the asking session or, for a query to every replica, by the serving one) and
:class:`~commcp_runtime.errors.RemoteError` (the server answered with an error; ``kind`` is
its error type)."""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Awaitable, Callable
from dataclasses import dataclass
from typing import Any

import zenoh

from commcp_runtime.bus.core import BusCore
from commcp_runtime.errors import BusError, BusTimeout, CommCPError, NoResponder, RemoteError, SchemaError
from commcp_runtime.schema.records import ErrorReply

log = logging.getLogger("commcp_runtime.bus")

QueryHandler = Callable[[str, bytes], Awaitable[bytes]]


TIMEOUT_KIND = "timeout"  # a Reply's ``kind`` for Zenoh's own error reply, sent at the query's timeout


@dataclass(frozen=True)
class Reply:
    """One reply to a query: ``payload`` on success; otherwise ``error`` (text, for a
    person) and ``kind`` (the server's error type, or ``TIMEOUT_KIND``)."""

    key: str
    payload: bytes
    error: str = ""
    kind: str = ""

    @property
    def ok(self) -> bool:
        return not self.error

    def failure(self, key: str) -> BusError:
        """The typed error of a failed reply to a query of ``key``."""
        if self.kind == TIMEOUT_KIND:
            return BusTimeout(f"query {key}: no reply in time (Zenoh: {self.error})")
        return RemoteError(f"query {key}: {self.kind}: {self.error}", kind=self.kind)


def _convert_reply(reply: Any) -> Reply:
    if reply.ok is not None:
        return Reply(str(reply.ok.key_expr), reply.ok.payload.to_bytes())
    err = reply.err
    raw = err.payload.to_bytes() if err is not None else b""
    try:
        sent = ErrorReply.from_bytes(raw)
    except SchemaError:  # no handler made it: Zenoh's own, which it sends when a query times out
        return Reply("", b"", raw[:4096].decode("utf-8", "replace") or "timeout", TIMEOUT_KIND)
    return Reply("", b"", sent.message or "error", sent.kind)


class _Replies:
    """A query's replies, collected on the loop: ``done`` at the query's completion, or at
    its first reply unless ``fan_out`` (later replies are then ignored)."""

    def __init__(self, loop: asyncio.AbstractEventLoop, fan_out: bool) -> None:
        self.done: asyncio.Future[None] = loop.create_future()
        self.replies: list[Reply] = []
        self._fan_out = fan_out

    def finish(self) -> None:
        if not self.done.done():
            self.done.set_result(None)

    def collect(self, reply: Reply) -> None:
        if self.done.done():
            return  # after the first reply of a single-answer query
        self.replies.append(reply)
        if not self._fan_out:
            self.finish()


class Queries(BusCore):
    """The bus' query operations."""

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
                query.reply_err(ErrorReply(kind=type(exc).__name__, message=str(exc)[:4096]).to_bytes())
        except Exception as exc:
            log.exception("queryable %s failed", key)
            if not self._closed:
                message = f"internal error: {type(exc).__name__}: {exc}"[:4096]
                query.reply_err(ErrorReply(kind="InternalError", message=message).to_bytes())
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
        replies = _Replies(self.loop, fan_out)
        kwargs: dict[str, Any] = {"payload": payload, "timeout": timeout, "consolidation": zenoh.ConsolidationMode.NONE}
        if fan_out:
            kwargs["target"] = zenoh.QueryTarget.ALL
        self.session.get(key, self._reply_handler(replies), **kwargs)
        try:
            await asyncio.wait_for(replies.done, timeout + 1.0)
        except TimeoutError:
            raise BusTimeout(f"query {key}: no completion within {timeout + 1.0:.1f} s") from None
        await asyncio.sleep(0)  # let replies scheduled before completion land
        return replies.replies

    def _reply_handler(self, replies: _Replies) -> Any:
        """Zenoh's callbacks for a query: each hands a reply, or the completion, to the loop.

        indirect=False: the two callbacks only hand over to the loop, so they run on Zenoh's
        own thread; the default starts a Python thread per query (about 1 ms of CPU each).
        """

        def on_reply(reply: Any) -> None:
            self._deliver(replies.collect, _convert_reply(reply))

        def on_done() -> None:
            self._deliver(replies.finish)

        return zenoh.handlers.Callback(on_reply, on_done, indirect=False)

    async def query_one(self, key: str, payload: bytes = b"", timeout: float = 10.0) -> bytes:
        """A query expecting one successful reply; raises NoResponder, BusTimeout or RemoteError otherwise."""
        started = self.loop.time()
        replies = await self.query(key, payload, timeout)
        return one_payload(key, replies, self.loop.time() - started, timeout)


def one_payload(key: str, replies: list[Reply], waited: float, timeout: float) -> bytes:
    """The payload of a query's first successful reply, or the typed error of its failure:
    ``RemoteError`` / ``BusTimeout`` from a failed reply; with none, ``NoResponder`` when the
    query ended early (nothing serves the key), ``BusTimeout`` otherwise."""
    for reply in replies:
        if reply.ok:
            return reply.payload
    if replies:
        raise replies[0].failure(key)
    if waited < 0.9 * timeout:
        raise NoResponder(f"query {key}: no reply (nothing serves it now; is its server running?)")
    raise BusTimeout(f"query {key}: no reply within {timeout:.1f} s (is its server running?)")
