"""Partners' publications, used in a deterministic order (DESIGN §4).

Every robot numbers all its publications (requests, messages, answers, status) with one
``seq``. An observation lists, per sender, the highest seq that must be visible at its
time; :meth:`Inbox.wait_for` waits until those have arrived and :meth:`Inbox.take`
hands out exactly the publications up to the marks, in (sender, seq) order, keeping later
ones for later steps. In realtime mode (no marks) everything received is used.

A publication can be missed (sent before this robot's subscription reached the sender,
or lost with a connection); after ``RECOVER_AFTER_S`` of waiting the inbox asks the
sender's ``history`` queryable for the missing seqs (:func:`pack_history` /
:func:`unpack_history` are that reply's format).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import struct
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field

from commcp_runtime.bus import Sample
from commcp_runtime.errors import CommCPError, SchemaError
from commcp_runtime.schema import BY_SCHEMA, Envelope
from commcp_runtime.schema.codec import Message

log = logging.getLogger(__name__)
RECOVER_AFTER_S = 1.0
Recover = Callable[[str, int, int], Awaitable[list[bytes]]]


def pack_history(payloads: list[bytes]) -> bytes:
    return b"".join(struct.pack("<I", len(p)) + p for p in payloads)


def unpack_history(blob: bytes) -> list[bytes]:
    out, i = [], 0
    while i + 4 <= len(blob):
        (n,) = struct.unpack_from("<I", blob, i)
        out.append(blob[i + 4 : i + 4 + n])
        i += 4 + n
    return out


def decode_any(payload: bytes) -> Message:
    """Decode a payload whose schema is named in its header."""
    if len(payload) < 8:
        raise SchemaError("payload: too short")
    (length,) = struct.unpack_from("<I", payload, 4)
    try:
        name = json.loads(payload[8 : 8 + length]).get("schema")
    except (ValueError, AttributeError) as exc:
        raise SchemaError(f"header: {exc}") from None
    cls = BY_SCHEMA.get(name) if isinstance(name, str) else None
    if cls is None:
        raise SchemaError(f"schema: unknown {name!r}")
    return cls.from_bytes(payload)


@dataclass
class _Sender:
    received: dict[int, Envelope] = field(default_factory=dict)
    used_up_to: int = -1

    def contiguous(self) -> int:
        seq = self.used_up_to
        while seq + 1 in self.received:
            seq += 1
        return seq


class Inbox:
    def __init__(self, me: str, run: str, recover: Recover | None = None) -> None:
        self.me, self.run, self.recover = me, run, recover
        self._senders: dict[str, _Sender] = {}
        self._arrived = asyncio.Event()
        self.rejected = 0

    def on_sample(self, sample: Sample) -> None:
        self.on_payload(sample.payload, sample.key)

    def on_payload(self, payload: bytes, where: str) -> None:
        try:
            msg = decode_any(payload)
        except SchemaError as exc:
            self.rejected += 1
            log.warning("dropped a malformed publication on %s: %s", where, exc)
            return
        if not isinstance(msg, Envelope) or msg.run != self.run or msg.sender == self.me:
            return
        sender = self._senders.setdefault(msg.sender, _Sender())
        if msg.seq > sender.used_up_to:
            sender.received[msg.seq] = msg
        self._arrived.set()

    def _missing(self, marks: dict[str, int]) -> dict[str, int]:
        return {s: m for s, m in marks.items()
                if self._senders.setdefault(s, _Sender()).contiguous() < m}

    async def wait_for(self, marks: dict[str, int], timeout: float) -> dict[str, int]:
        """Wait until every sender's publications up to its mark are here; returns what is missing."""
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout
        recover_at = loop.time() + RECOVER_AFTER_S
        while missing := self._missing(marks):
            remaining = deadline - loop.time()
            if remaining <= 0:
                return missing
            if self.recover is not None and loop.time() >= recover_at:
                await self._recover(missing)
                recover_at = loop.time() + RECOVER_AFTER_S
                continue
            self._arrived.clear()
            wait = min(remaining, recover_at - loop.time()) if self.recover is not None else remaining
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self._arrived.wait(), max(wait, 0.0))
        return {}

    async def _recover(self, missing: dict[str, int]) -> None:
        assert self.recover is not None
        for sender, mark in missing.items():
            first = self._senders[sender].contiguous() + 1
            try:
                payloads = await self.recover(sender, first, mark)
            except CommCPError as exc:
                log.warning("could not recover %s's publications %d..%d: %s", sender, first, mark, exc)
                continue
            log.info("recovered %d of %s's publications %d..%d from its history", len(payloads), sender, first, mark)
            for payload in payloads:
                self.on_payload(payload, f"{sender}/history")

    def take(self, marks: dict[str, int] | None) -> list[Envelope]:
        """Publications up to the marks (everything received when ``marks`` is None)."""
        out: list[Envelope] = []
        for name in sorted(self._senders):
            sender = self._senders[name]
            limit = max(sender.received, default=-1) if marks is None else marks.get(name, sender.used_up_to)
            for seq in sorted(s for s in sender.received if s <= limit):
                out.append(sender.received.pop(seq))
            sender.used_up_to = max(sender.used_up_to, limit)
        return out
