"""Publish and subscribe. Subscriptions have bounded queues; when one is full the **oldest**
sample is dropped and counted (``Subscription.dropped``): a slow consumer sees the newest
data, the network and the other subscribers never wait for it. What Zenoh's threads hand
a subscription and the loop has not taken yet is bounded too (``core.HandOver``: past it a
new sample is dropped, counted in ``Bus.overrun``).

Every publication carries its sender's wall-clock send time (nanoseconds since the epoch,
8 bytes little-endian) as the Zenoh attachment, and a :class:`Sample` says how long it took
from the sender's ``publish`` to the receiving event loop (``latency_s``): the bus latency
a scaling benchmark reports. Across hosts the figure includes the hosts' clock offset.
A publisher may append a few bytes of its own to that attachment (``publish(meta=...)``,
``Sample.meta``): the robots put there which of their seqs the receiver is not sent
(docs/architecture.md, "Key expressions")."""

from __future__ import annotations

import asyncio
import struct
import time
from collections.abc import AsyncIterator, Callable
from dataclasses import dataclass
from typing import Any

import zenoh

from commcp_runtime.bus.core import BusCore
from commcp_runtime.errors import BusError


@dataclass(frozen=True)
class Sample:
    key: str
    payload: bytes
    latency_s: float | None = None  # sender's publish to this loop; None without a send stamp
    meta: bytes = b""  # what the publisher appended to the send stamp


MAX_META = 4096


def _stamp(meta: bytes = b"") -> bytes:
    return struct.pack("<q", time.time_ns()) + meta


def _sample(raw: Any) -> Sample:
    """A bus sample from a Zenoh sample, built on the loop (so its latency includes the hand-over)."""
    attachment = raw.attachment
    sent = attachment.to_bytes() if attachment is not None else b""
    stamped = 8 <= len(sent) <= 8 + MAX_META
    latency = (time.time_ns() - struct.unpack("<q", sent[:8])[0]) / 1e9 if stamped else None
    return Sample(str(raw.key_expr), raw.payload.to_bytes(), latency, sent[8:] if stamped else b"")


class Subscription:
    """A bounded async stream of samples (drop-oldest when full)."""

    def __init__(self, bus: BusCore, maxsize: int) -> None:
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


class PubSub(BusCore):
    """The bus' publish / subscribe operations."""

    def publish(
        self, key: str, payload: bytes, encoding: str | None = None, lossy: bool = False, meta: bytes = b""
    ) -> None:
        """Publish ``payload``. By default congestion blocks the sender instead of dropping
        the sample (Zenoh's default for puts is to drop): the protocol's messages must all
        arrive. ``lossy=True`` is for high-rate data where the newest sample is enough.
        ``meta`` (at most ``MAX_META`` bytes) travels after the send stamp, as ``Sample.meta``."""
        if self._closed:
            raise BusError(f"publish on {key}: bus is closed")
        if len(meta) > MAX_META:
            raise BusError(f"publish on {key}: meta of {len(meta)} bytes, at most {MAX_META}")
        control = zenoh.CongestionControl.DROP if lossy else zenoh.CongestionControl.BLOCK
        self.session.put(key, payload, encoding=encoding, congestion_control=control, attachment=_stamp(meta))

    def subscribe(self, key: str, maxsize: int = 1024) -> Subscription:
        sub = Subscription(self, maxsize)
        on_sample = self._handover(lambda raw: sub._push(_sample(raw)))
        sub._handle = self._track(self.session.declare_subscriber(key, on_sample))
        return sub

    def subscribe_callback(self, key: str, callback: Callable[[Sample], None]) -> Any:
        """Call ``callback(sample)`` on the loop for each sample; returns a handle to close.
        A sample that finds the loop too far behind is dropped (``Bus.overrun``, :class:`HandOver`)."""
        on_sample = self._handover(lambda raw: callback(_sample(raw)))
        return self._track(self.session.declare_subscriber(key, on_sample))
