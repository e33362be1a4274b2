"""What the sim host keeps so that a crashed robot can be restarted and rejoin its episode.

:class:`PublicationRecord` holds every publication of every robot of the run as it
arrives (request, message, answer, status), by sender and seq, so a restarted agent gets
its own back (``Rejoin.publications``) and goes on numbering after them, and its
``history`` queryable can serve partners what they missed.

What one robot (or a holder of its certificate) can make the record keep is bounded: a
publication beyond ``RECORD_WINDOW`` seqs past the robot's contiguous record is dropped
(counted ``beyond-window``), and so is one past ``MAX_RECORD`` publications or
``MAX_RECORD_BYTES`` of payload of that robot (``over-budget``), unless the record holds
higher seqs beyond its contiguous part: the highest of those are dropped for it (lower
seqs win, so a flood at seqs the robot has not reached never keeps the robot's own
publications out); an episode's robot
publishes a few thousand at most, of a few kB each (docs/security.md, "Bounds"). Such a
publication, or one already recorded, is dropped before it is decoded when its header
says so (:func:`~commcp_runtime.schema.publications.peek`).
"""

from __future__ import annotations

import asyncio
import contextlib
import heapq
import logging

from commcp_runtime import keys
from commcp_runtime.bus import Sample
from commcp_runtime.errors import CommCPError, SchemaError
from commcp_runtime.ratelimit import Throttled
from commcp_runtime.schema import Envelope
from commcp_runtime.schema.publications import Published, decode_any, history_entry, peek

log = logging.getLogger("sim")
RECORD_WINDOW = 1 << 14  # seqs past a robot's contiguous record that are kept
MAX_RECORD = 1 << 16  # publications kept per robot
MAX_RECORD_BYTES = 64 << 20  # their payloads' bytes, per robot


class PublicationRecord:
    """Every robot's publications, by seq (first arrival kept: a seq is never reused)."""

    def __init__(self, run: str, robots: list[str]) -> None:
        self.run = run
        self._by_robot: dict[str, dict[int, Published]] = {rid: {} for rid in robots}
        self._top = dict.fromkeys(robots, -1)  # contiguous record, as far as last computed
        self._bytes = dict.fromkeys(robots, 0)
        self._high: dict[str, list[int]] = {rid: [] for rid in robots}  # every recorded seq, negated: a max-heap
        self._changed = asyncio.Event()
        self.warnings = Throttled(log)

    def on_sample(self, sample: Sample) -> None:
        self.add(sample.key, sample.payload)

    def add(self, key: str, payload: bytes) -> None:
        try:
            rid = keys.robot_of_key(key)
        except CommCPError:
            return
        record = self._by_robot.get(rid)
        if record is None or self._dropped_early(rid, record, payload):
            return
        try:
            msg = decode_any(payload)
        except SchemaError as exc:
            self.warnings.warn("malformed", "dropped a malformed publication on %s: %s", key, exc)
            return
        if not isinstance(msg, Envelope) or msg.run != self.run:
            return
        if msg.sender != rid:
            self.warnings.warn("forged", "dropped a publication on %s that claims to be from %s", key, msg.sender)
            return
        if not self._kept(rid, record, msg.seq, len(payload), evict=True):
            return
        record[msg.seq] = history_entry(payload, msg)
        heapq.heappush(self._high[rid], -msg.seq)
        self._bytes[rid] += len(payload)
        self._changed.set()

    def _kept(self, rid: str, record: dict[int, Published], seq: int, size: int, evict: bool) -> bool:
        """Whether publication ``seq`` of ``rid`` (``size`` bytes) is new and within the
        record's bounds (counted when it is not). A full record makes room for it (``evict``)
        by dropping the highest seqs above it and above the contiguous record: the lowest
        seqs win, so a flood at seqs the robot has not reached cannot keep its own out."""
        if seq in record:
            return False
        top = self.contiguous(rid)
        if seq > top + RECORD_WINDOW:
            self.warnings.warn("beyond-window", "dropped %s's seq %d: beyond the record's window", rid, seq)
            return False
        while self._full(rid, record, size):
            highest = -self._high[rid][0] if self._high[rid] else -1
            if highest <= max(seq, top):
                self.warnings.warn("over-budget", "dropped %s's seq %d: the record of %s is full", rid, seq, rid)
                return False
            if not evict:
                return True  # decided once it is decoded
            heapq.heappop(self._high[rid])
            self._bytes[rid] -= len(record.pop(highest)[1])
            self.warnings.warn("over-budget", "dropped %s's seq %d from the full record for seq %d", rid, highest, seq)
        return True

    def _full(self, rid: str, record: dict[int, Published], size: int) -> bool:
        return len(record) >= MAX_RECORD or self._bytes[rid] + size > MAX_RECORD_BYTES

    def _dropped_early(self, rid: str, record: dict[int, Published], payload: bytes) -> bool:
        """Whether ``payload`` is dropped for its seq (or size) alone, read from its header
        before it is decoded (a flood of large publications costs microseconds each)."""
        head = peek(payload)
        if head is None or head[:2] != (self.run, rid):
            return False
        return not self._kept(rid, record, head[2], len(payload), evict=False)

    def size(self, rid: str) -> tuple[int, int]:
        """Publications and payload bytes of ``rid`` in the record."""
        return len(self._by_robot[rid]), self._bytes[rid]

    @property
    def rejected(self) -> int:
        """Malformed publications dropped."""
        return self.warnings.count("malformed")

    def contiguous(self, rid: str) -> int:
        """The highest seq up to which every publication of ``rid`` is here (-1: none)."""
        record, seq = self._by_robot[rid], self._top[rid]
        while seq + 1 in record:
            seq += 1
        self._top[rid] = seq
        return seq

    def payloads(self, rid: str) -> list[bytes]:
        """``rid``'s publications 0.. up to the first gap."""
        return [payload for _, payload, _ in self.entries(rid)]

    def entries(self, rid: str) -> list[Published]:
        """``rid``'s publications 0.. up to the first gap, each with its addressee."""
        record = self._by_robot[rid]
        return [record[s] for s in range(self.contiguous(rid) + 1)]

    def beyond(self, rid: str) -> list[int]:
        """Seqs of ``rid`` that arrived after a gap (not in :meth:`payloads`)."""
        top = self.contiguous(rid)
        return sorted(s for s in self._by_robot[rid] if s > top)

    async def wait_contiguous(self, rid: str, seq: int, timeout: float) -> bool:
        """Wait until ``rid``'s publications up to ``seq`` are all here; False after ``timeout``."""
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout
        while self.contiguous(rid) < seq:
            remaining = deadline - loop.time()
            if remaining <= 0:
                return False
            self._changed.clear()
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self._changed.wait(), remaining)
        return True
