"""Partners' publications, used in a deterministic order (docs/architecture.md, "Time").

Every robot numbers all its publications (requests, messages, answers, status) with one
``seq``. An observation lists, per sender, the highest seq that must be visible at its
time; :meth:`Inbox.wait_for` waits until those have arrived and :meth:`Inbox.take`
hands out exactly the publications up to the marks, in (sender, seq) order, keeping later
ones for later steps. In realtime mode (no marks) everything received is used.

A publication can be missed (sent before this robot's subscription reached the sender,
or lost with a connection); after ``RECOVER_AFTER_S`` of waiting the inbox asks the
sender's ``history`` queryable for the missing seqs, as this robot: the reply holds what
was for it and names the seqs that were not (:func:`pack_history` /
:func:`unpack_history` are that reply's format).

Messages and shared answers reach their receiver only (their keys end in it), so a
sender's seqs have gaps at every receiver: each live publication's meta names the
sender's previous one for this robot (:mod:`agents.links`), and the seqs between count as
accounted for ("skipped"); so does a publication recovered from a history that is
addressed to another robot (it is not kept). A live sample addressed to another robot
(which the subscriptions never ask for) is dropped and counted as ``misrouted``.

What a peer sends is not trusted (docs/security.md): a publication whose payload
``sender`` is not the robot of the key it came on (or of the history it was recovered
from) is dropped as forged; the first publication of a seq is kept, and a different one
with the same seq later is dropped as a conflict (an identical copy, such as a recovered
one, is no conflict); a :class:`SharedAnswer` must name a question of the episode, with
that question's owner and one of its choices' letters (checked once :meth:`Inbox.expect`
has the episode's questions). Each kind is counted in :attr:`Inbox.counts` and warned of
at a bounded rate.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field

from agents.links import MAX_SKIP, addressee, prev_for
from commcp_runtime import keys
from commcp_runtime.bus import Sample
from commcp_runtime.errors import CommCPError, SchemaError
from commcp_runtime.ratelimit import Throttled
from commcp_runtime.schema import Envelope, QuestionSpec, SharedAnswer
from commcp_runtime.schema.publications import decode_any, pack_history, unpack_history
from commcp_runtime.stats import Timings

log = logging.getLogger(__name__)
RECOVER_AFTER_S = 1.0
RECOVER_MAX_S = 5.0  # recovery attempts back off from RECOVER_AFTER_S to this
INFO_EVERY_S = 10.0
Recovered = tuple[list[bytes], list[int]]  # a sender's publications for this robot, and the seqs not for it
Recover = Callable[[str, int, int], Awaitable[Recovered]]

__all__ = ["Inbox", "Recover", "Recovered", "decode_any", "pack_history", "seq_ranges", "unpack_history"]


def seq_ranges(seqs: list[int]) -> str:
    """``[3, 4, 5, 9]`` as ``3..5, 9``."""
    runs: list[list[int]] = []
    for s in sorted(seqs):
        if runs and runs[-1][1] == s - 1:
            runs[-1][1] = s
        else:
            runs.append([s, s])
    return ", ".join(str(a) if a == b else f"{a}..{b}" for a, b in runs)


@dataclass
class _Sender:
    received: dict[int, Envelope] = field(default_factory=dict)
    raw: dict[int, bytes] = field(default_factory=dict)  # the payload each seq came as
    skipped: set[int] = field(default_factory=set)  # seqs known not to be for this robot
    used_up_to: int = -1

    def contiguous(self) -> int:
        seq = self.used_up_to
        while seq + 1 in self.received or seq + 1 in self.skipped:
            seq += 1
        return seq

    def skip(self, first: int, end: int) -> None:
        """Seqs ``first..end-1`` were not for this robot (those received stay received)."""
        first = max(first, self.used_up_to + 1)
        if end - first > MAX_SKIP:
            return
        self.skipped.update(s for s in range(first, end) if s not in self.received)


class Inbox:
    def __init__(self, me: str, run: str, recover: Recover | None = None) -> None:
        self.me, self.run, self.recover = me, run, recover
        self._senders: dict[str, _Sender] = {}
        self._arrived = asyncio.Event()
        self._questions: dict[str, QuestionSpec] | None = None
        self.warnings = Throttled(log)
        self.latency = Timings()  # partners' publications: sender's publish to this loop

    @property
    def counts(self) -> dict[str, int]:
        """Dropped publications by kind: malformed, forged, conflict, invalid-answer, misrouted."""
        return self.warnings.counts

    @property
    def rejected(self) -> int:
        """Malformed publications dropped."""
        return self.warnings.count("malformed")

    def expect(self, questions: tuple[QuestionSpec, ...]) -> None:
        """The episode's questions: shared answers are checked against them from now on
        (and those received before are checked now)."""
        self._questions = {q.qid: q for q in questions}
        for sender in self._senders.values():
            for seq, msg in list(sender.received.items()):
                if not self._valid(msg):
                    del sender.received[seq], sender.raw[seq]

    def on_sample(self, sample: Sample) -> None:
        try:
            sender = keys.robot_of_key(sample.key)
        except CommCPError:
            self.warnings.warn("malformed", "dropped a publication on %s: its key names no robot", sample.key)
            return
        to = keys.receiver_of_key(sample.key)
        if to is not None and to != self.me:
            self.warnings.warn("misrouted", "dropped a publication on %s: it is addressed to %s", sample.key, to)
            return
        if sender != self.me:
            self.latency.add(sample.latency_s)
        self.on_payload(sample.payload, sender, sample.key, prev_for(sample.meta, self.me))

    def on_payload(self, payload: bytes, sender: str, where: str = "", prev: int | None = None) -> None:
        """A publication that came from ``sender``'s key (or ``sender``'s history); ``prev``:
        the sender's publication for this robot before it, read from the sample's meta."""
        where = where or f"{sender}/history"
        try:
            msg = decode_any(payload)
        except SchemaError as exc:
            self.warnings.warn("malformed", "dropped a malformed publication on %s: %s", where, exc)
            return
        if not isinstance(msg, Envelope) or msg.run != self.run or sender == self.me:
            return
        if msg.sender != sender:
            self.warnings.warn(
                "forged", "dropped a publication on %s that claims to be from %s (forged?)", where, msg.sender
            )
            return
        if not self._valid(msg):
            return
        record = self._senders.setdefault(sender, _Sender())
        if msg.seq <= record.used_up_to:
            return
        if addressee(msg) not in (None, self.me):  # recovered from a history: not for this robot
            if msg.seq not in record.received:
                record.skipped.add(msg.seq)
                self._arrived.set()
            return
        kept = record.raw.setdefault(msg.seq, payload)
        if kept != payload:
            self.warnings.warn(
                "conflict", "dropped %s's seq %d on %s: it differs from the one received first", sender, msg.seq, where
            )
            return
        record.received.setdefault(msg.seq, msg)
        record.skipped.discard(msg.seq)
        if prev is not None:
            record.skip(prev + 1, msg.seq)
        self._arrived.set()

    def _valid(self, msg: Envelope) -> bool:
        """False (warned, counted) for a shared answer that does not fit the question it names."""
        if not isinstance(msg, SharedAnswer) or self._questions is None:
            return True
        question = self._questions.get(msg.qid)
        if question is None:
            problem = f"it names no question of the episode ({msg.qid})"
        elif question.owner != msg.owner:
            problem = f"it says {msg.owner} owns {msg.qid}, whose owner is {question.owner}"
        elif msg.letter not in question.letters:
            problem = f"its letter {msg.letter} is not one of {msg.qid}'s {len(question.choices)} choices"
        else:
            return True
        self.warnings.warn("invalid-answer", "dropped %s's shared answer seq %d: %s", msg.sender, msg.seq, problem)
        return False

    def _missing(self, marks: dict[str, int]) -> dict[str, int]:
        return {s: m for s, m in marks.items() if self._senders.setdefault(s, _Sender()).contiguous() < m}

    def missing_seqs(self, marks: dict[str, int]) -> dict[str, list[int]]:
        """Per sender, the seqs up to its mark that have not arrived."""
        out = {}
        for name, mark in self._missing(marks).items():
            sender = self._senders[name]
            known = sender.received.keys() | sender.skipped
            out[name] = [s for s in range(sender.used_up_to + 1, mark + 1) if s not in known]
        return out

    def describe(self, marks: dict[str, int]) -> str:
        return "; ".join(f"{name}'s seqs {seq_ranges(seqs)}" for name, seqs in sorted(self.missing_seqs(marks).items()))

    async def wait_for(self, marks: dict[str, int], timeout: float, info_every: float = INFO_EVERY_S) -> dict[str, int]:
        """Wait until every sender's publications up to its mark are here; returns what is missing.

        Missing publications are asked from their senders' histories after
        ``RECOVER_AFTER_S``, then again with a doubling pause up to ``RECOVER_MAX_S``; every
        ``info_every`` s of waiting an info line says what it waits for.
        """
        loop = asyncio.get_running_loop()
        started = loop.time()
        deadline = started + timeout
        pause = RECOVER_AFTER_S
        recover_at = started + pause
        info_at = started + info_every
        while missing := self._missing(marks):
            now = loop.time()
            remaining = deadline - now
            if remaining <= 0:
                return missing
            if now >= info_at:
                log.info(
                    "%s waits for %s (%.0f s so far, asking their senders' histories)",
                    self.me,
                    self.describe(marks),
                    now - started,
                )
                info_at = now + info_every
            if self.recover is not None and now >= recover_at:
                await self._recover(missing, quiet=now - started > info_every)
                pause = min(pause * 2, RECOVER_MAX_S)
                recover_at = loop.time() + pause
                continue
            self._arrived.clear()
            wake = min(deadline, info_at, recover_at if self.recover is not None else deadline)
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self._arrived.wait(), max(wake - now, 0.0))
        return {}

    async def _recover(self, missing: dict[str, int], quiet: bool = False) -> None:
        """Ask each sender's history for what is missing (``quiet``: failures at debug level,
        the periodic info line says what is still awaited)."""
        assert self.recover is not None
        for sender, mark in missing.items():
            first = self._senders[sender].contiguous() + 1
            try:
                payloads, not_for_me = await self.recover(sender, first, mark)
            except CommCPError as exc:
                log.log(
                    logging.DEBUG if quiet else logging.WARNING,
                    "could not recover %s's publications %d..%d: %s",
                    sender,
                    first,
                    mark,
                    exc,
                )
                continue
            if payloads:
                log.info(
                    "recovered %d of %s's publications %d..%d from its history", len(payloads), sender, first, mark
                )
            self.on_skipped(sender, not_for_me)
            for payload in payloads:
                self.on_payload(payload, sender)

    def on_skipped(self, sender: str, seqs: list[int]) -> None:
        """Seqs of ``sender`` that a history reply names as not for this robot: accounted for."""
        record = self._senders.setdefault(sender, _Sender())
        fresh = [s for s in seqs if s > record.used_up_to and s not in record.received]
        if fresh:
            record.skipped.update(fresh)
            self._arrived.set()

    def take(self, marks: dict[str, int] | None) -> list[Envelope]:
        """Publications up to the marks (everything received when ``marks`` is None)."""
        out: list[Envelope] = []
        for name in sorted(self._senders):
            sender = self._senders[name]
            limit = max(sender.received, default=-1) if marks is None else marks.get(name, sender.used_up_to)
            for seq in sorted(s for s in sender.received if s <= limit):
                out.append(sender.received.pop(seq))
                sender.raw.pop(seq, None)
            sender.used_up_to = max(sender.used_up_to, limit)
            sender.skipped = {s for s in sender.skipped if s > sender.used_up_to}
        return out
