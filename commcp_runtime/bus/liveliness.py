"""Liveliness: tokens a process declares while it is up, and watchers of the tokens under
a key (who is up, with join / leave events)."""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import zenoh

from commcp_runtime.bus.core import BusCore
from commcp_runtime.errors import BusError


@dataclass(frozen=True)
class MemberEvent:
    key: str
    joined: bool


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

    async def first_member(self, key: str, timeout: float, close: Callable[[], None]) -> None:
        """Wait until a token under ``key`` is seen (BusError after ``timeout``), then ``close``."""
        try:
            await self.wait_until(bool, timeout, what=key)
        finally:
            close()


class Liveliness(BusCore):
    """The bus' liveliness operations."""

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
        await watcher.first_member(key, timeout, lambda: self._undeclare(watcher._handle))
