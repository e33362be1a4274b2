"""What a receiver keeps of one sender's publications, within stated bounds (docs/security.md, "Bounds").

A sender's seqs are accounted for at a receiver when they were received, named as not for
it (skipped) or used by a step. :class:`SenderRecord` keeps them so that what one
publication costs is O(its size), whatever its seq and its meta claim:

* the skipped seqs are disjoint half-open ranges (:class:`SeqRanges`), one per claim, not
  one entry per seq, and only above the ``frontier`` (the highest seq up to which every seq
  is accounted for);
* a publication whose seq is beyond ``frontier + SEQ_WINDOW`` is dropped (counted
  ``beyond-window``): a publication that was genuinely for the receiver comes back from a
  history once the frontier has moved up to it;
* at most ``MAX_HELD`` publications and ``MAX_HELD_BYTES`` of payload are held (received,
  not yet used); one more is dropped (counted ``over-budget``), unless higher seqs above the
  frontier are held: the highest of those are dropped for it (lower seqs win, so a flood at
  seqs the sender has not reached cannot keep its real publications out; one dropped so
  comes back from a history like any other);
* a conflict is detected against a 16-byte digest of the first payload of a seq, not a
  copy of it.

Per sender, then: at most ``MAX_HELD`` decoded publications of at most ``MAX_HELD_BYTES``
of payload in all, as many 16-byte digests, and at most ``SEQ_WINDOW // 2`` skipped ranges.
"""

from __future__ import annotations

import bisect
import hashlib
import heapq
from collections.abc import Iterable
from dataclasses import dataclass, field

from commcp_runtime.schema import Envelope

SEQ_WINDOW = 1 << 14  # seqs above a sender's frontier a receiver accepts
MAX_HELD = 1 << 14  # publications of one sender held for later steps
MAX_HELD_BYTES = 4 << 20  # their payloads' bytes (decoded, about 4x that: 50 kB messages take 185 kB)


class SeqRanges:
    """Disjoint, sorted half-open ranges ``[start, end)`` of seqs."""

    def __init__(self) -> None:
        self.starts: list[int] = []
        self.ends: list[int] = []

    def __len__(self) -> int:
        return len(self.starts)

    def __contains__(self, seq: int) -> bool:
        i = bisect.bisect_right(self.starts, seq) - 1
        return i >= 0 and seq < self.ends[i]

    def add(self, first: int, end: int) -> None:
        """Add ``first..end-1``, merged with the ranges it touches."""
        if end <= first:
            return
        lo = bisect.bisect_left(self.ends, first)  # the first range that ends at or after first
        hi = bisect.bisect_right(self.starts, end)  # past the last range that starts at or before end
        if lo < hi:
            first, end = min(first, self.starts[lo]), max(end, self.ends[hi - 1])
        self.starts[lo:hi], self.ends[lo:hi] = [first], [end]

    def add_all(self, seqs: Iterable[int]) -> None:
        run: list[int] = []
        for s in sorted(set(seqs)):
            if run and s == run[1]:
                run[1] = s + 1
                continue
            if run:
                self.add(run[0], run[1])
            run = [s, s + 1]
        if run:
            self.add(run[0], run[1])

    def run_end(self, seq: int) -> int:
        """The end of the range holding ``seq``; ``seq`` itself when none does."""
        i = bisect.bisect_right(self.starts, seq) - 1
        return self.ends[i] if i >= 0 and seq < self.ends[i] else seq

    def drop_below(self, seq: int) -> None:
        """Forget the seqs below ``seq``."""
        i = bisect.bisect_right(self.ends, seq)
        del self.starts[:i], self.ends[:i]
        if self.starts and self.starts[0] < seq:
            self.starts[0] = seq


def digest(payload: bytes) -> bytes:
    return hashlib.blake2b(payload, digest_size=16).digest()


@dataclass
class SenderRecord:
    """One sender's publications at a receiver (see the module's bounds)."""

    received: dict[int, Envelope] = field(default_factory=dict)
    digests: dict[int, bytes] = field(default_factory=dict)  # of the payload each seq came as first
    sizes: dict[int, int] = field(default_factory=dict)
    held_bytes: int = 0
    skipped: SeqRanges = field(default_factory=SeqRanges)  # seqs known not to be for this robot
    used_up_to: int = -1
    frontier: int = -1  # every seq up to here is received, skipped or used
    high: list[int] = field(default_factory=list)  # held seqs negated, a max-heap (used ones pruned when on top)

    def contiguous(self) -> int:
        seq = max(self.frontier, self.used_up_to)
        while True:
            if seq + 1 in self.received:
                seq += 1
                continue
            end = self.skipped.run_end(seq + 1)
            if end == seq + 1:
                break
            seq = end - 1
        self.frontier = seq
        self.skipped.drop_below(seq + 1)
        return seq

    def in_window(self, seq: int) -> bool:
        return seq <= self.contiguous() + SEQ_WINDOW

    def over_budget(self, seq: int, size: int) -> bool:
        """Whether holding one more publication (at a new ``seq``, of ``size`` bytes) passes a bound."""
        if seq in self.received:
            return False
        return len(self.received) >= MAX_HELD or self.held_bytes + size > MAX_HELD_BYTES

    def highest_held(self) -> int:
        """The highest seq held (-1: none)."""
        while self.high and -self.high[0] not in self.received:
            heapq.heappop(self.high)
        return -self.high[0] if self.high else -1

    def can_make_room(self, seq: int) -> bool:
        """Whether publications held above ``seq`` and above the frontier could be dropped for it."""
        return self.highest_held() > max(seq, self.contiguous())

    def make_room(self, seq: int, size: int) -> list[int]:
        """Forget the highest held publications above ``seq`` and the frontier until one of
        ``size`` bytes at ``seq`` fits the budget, or none is left; the seqs forgotten."""
        out = []
        while self.over_budget(seq, size) and self.can_make_room(seq):
            top = self.highest_held()
            self.forget(top)
            out.append(top)
        return out

    def keep(self, seq: int, payload: bytes, msg: Envelope) -> bool:
        """Hold ``msg`` (first arrival of its seq); False when ``payload`` differs from that first one."""
        kept = self.digests.setdefault(seq, digest(payload))
        if seq in self.received:
            return kept == digest(payload)
        self.received[seq], self.sizes[seq] = msg, len(payload)
        self.held_bytes += len(payload)
        heapq.heappush(self.high, -seq)
        if len(self.high) > 2 * len(self.received) + 64:  # mostly used seqs: rebuilt from the held ones
            self.high = [-s for s in self.received]
            heapq.heapify(self.high)
        return True

    def forget(self, seq: int) -> Envelope:
        self.digests.pop(seq, None)
        self.held_bytes -= self.sizes.pop(seq, 0)
        return self.received.pop(seq)

    def skip(self, first: int, end: int) -> None:
        """Seqs ``first..end-1`` were not for this robot (those received stay received)."""
        self.skipped.add(max(first, self.frontier + 1, self.used_up_to + 1), end)

    def skip_seqs(self, seqs: Iterable[int]) -> None:
        top = self.contiguous() + SEQ_WINDOW
        self.skipped.add_all(s for s in seqs if self.frontier < s <= top)

    def known(self, seq: int) -> bool:
        return seq <= self.frontier or seq in self.received or seq in self.skipped

    def used(self, limit: int) -> list[Envelope]:
        """The publications up to ``limit``, in seq order; everything up to it counts as used."""
        out = [self.forget(seq) for seq in sorted(s for s in self.received if s <= limit)]
        self.used_up_to = max(self.used_up_to, limit)
        self.frontier = max(self.frontier, self.used_up_to)
        self.skipped.drop_below(self.frontier + 1)
        return out

    def reset(self) -> None:
        """Recompute the frontier (after held publications were dropped)."""
        self.frontier = self.used_up_to
