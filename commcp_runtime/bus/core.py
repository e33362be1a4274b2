"""The state every part of a :class:`~commcp_runtime.bus.Bus` shares: its Zenoh session,
its event loop, what it declared, and the hand-over of Zenoh's callbacks to the loop.

A subscription's samples are handed over through a :class:`HandOver`: at most
``MAX_PENDING`` samples and ``MAX_PENDING_BYTES`` of payload handed to the loop and not yet
run there; past that a new sample is dropped and counted. Without it a peer publishing
faster than the loop consumes (a flood of large publications, each decoded on the loop)
grows the process without bound (2.2 GB in about 35 s of 41 kB messages at 1,400 a second)
(docs/security.md, "Bounds"). What a robot misses so is recovered from its sender's history.
"""

from __future__ import annotations

import asyncio
import contextlib
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

MAX_PENDING = 4096  # samples of one subscription handed to the loop, not yet run there
MAX_PENDING_BYTES = 8 << 20  # their payloads' bytes


class HandOver:
    """One subscription's samples between Zenoh's threads and the loop, bounded (see the module)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self.samples = 0
        self.bytes = 0
        self.dropped = 0

    def admit(self, size: int) -> bool:
        """Whether a sample of ``size`` bytes may be handed over (Zenoh's thread); counted when not.
        One sample always may, whatever its size."""
        with self._lock:
            if self.samples and (self.samples >= MAX_PENDING or self.bytes + size > MAX_PENDING_BYTES):
                self.dropped += 1
                return False
            self.samples += 1
            self.bytes += size
            return True

    def release(self, size: int) -> None:
        """The loop took an admitted sample of ``size`` bytes."""
        with self._lock:
            self.samples -= 1
            self.bytes -= size


@dataclass
class BusCore:
    """One process' Zenoh session, driven from an asyncio loop (without its operations)."""

    session: Any
    loop: asyncio.AbstractEventLoop
    _declared: list[Any] = field(default_factory=list)
    _closed: bool = False
    _handovers: list[HandOver] = field(default_factory=list)

    @property
    def closed(self) -> bool:
        return self._closed

    @property
    def overrun(self) -> int:
        """Samples dropped because the loop was too far behind (see :class:`HandOver`)."""
        return sum(h.dropped for h in self._handovers)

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

    def _handover(self, fn: Callable[[Any], None]) -> Callable[[Any], None]:
        """A Zenoh sample callback that hands each sample to ``fn`` on the loop, through a :class:`HandOver`."""
        gate = HandOver()
        self._handovers.append(gate)

        def taken(raw: Any, size: int) -> None:
            gate.release(size)
            fn(raw)

        def on_sample(raw: Any) -> None:
            size = len(raw.payload)
            if gate.admit(size):
                if self._closed or self.loop.is_closed():
                    gate.release(size)
                    return
                try:
                    self.loop.call_soon_threadsafe(self._guarded, taken, (raw, size))
                except RuntimeError:  # the loop closed between the check and the call
                    gate.release(size)

        return on_sample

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
