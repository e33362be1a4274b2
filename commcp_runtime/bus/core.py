"""The state every part of a :class:`~commcp_runtime.bus.Bus` shares: its Zenoh session,
its event loop, what it declared, and the hand-over of Zenoh's callbacks to the loop."""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any


@dataclass
class BusCore:
    """One process' Zenoh session, driven from an asyncio loop (without its operations)."""

    session: Any
    loop: asyncio.AbstractEventLoop
    _declared: list[Any] = field(default_factory=list)
    _closed: bool = False

    @property
    def closed(self) -> bool:
        return self._closed

    def zid(self) -> str:
        return str(self.session.info.zid())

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

    async def close(self) -> None:
        """Undeclare everything declared, then close the session (idempotent)."""
        if self._closed:
            return
        self._closed = True
        for handle in reversed(self._declared):
            with contextlib.suppress(Exception):
                handle.undeclare()
        self._declared.clear()
        with contextlib.suppress(Exception):
            await asyncio.to_thread(self.session.close)
