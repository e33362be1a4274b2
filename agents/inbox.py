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

What one sender can make a receiver keep is bounded (:mod:`agents.seqranges`): seqs
beyond its window are dropped (``beyond-window``), held publications past the budget
(``over-budget``), and publications on the key of a robot that is not in the episode
(``stranger``; before the episode is known, past ``MAX_SENDERS`` senders); a full budget
makes room for a lower seq by dropping the highest held ones above it. A publication whose
header names a seq already used, beyond the window, held already with the same bytes, or
past a full budget is done with before it is decoded
(:func:`~commcp_runtime.schema.publications.peek`), so that what such a flood costs does
not grow with the publications' size.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from collections.abc import Awaitable, Callable

from agents.links import addressee, prev_for
from agents.seqranges import SEQ_WINDOW, SenderRecord, digest
from commcp_runtime import keys
from commcp_runtime.bus import Sample
from commcp_runtime.errors import CommCPError, SchemaError
from commcp_runtime.ratelimit import Throttled
from commcp_runtime.schema import Envelope, QuestionSpec, SharedAnswer
from commcp_runtime.schema.publications import decode_any, pack_history, peek, unpack_history
from commcp_runtime.stats import Timings
from commcp_runtime.wording import counted

log = logging.getLogger(__name__)
RECOVER_AFTER_S = 1.0
RECOVER_MAX_S = 5.0  # recovery attempts back off from RECOVER_AFTER_S to this
INFO_EVERY_S = 10.0
MAX_SENDERS = 64  # senders an inbox keeps records of before it knows the episode's robots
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


class Inbox:
    def __init__(self, me: str, run: str, recover: Recover | None = None) -> None:
        self.me, self.run, self.recover = me, run, recover
        self._senders: dict[str, SenderRecord] = {}
        self._robots: frozenset[str] | None = None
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

    def expect(self, questions: tuple[QuestionSpec, ...], robots: list[str] | None = None) -> None:
        """The episode's questions (and robots): shared answers are checked against them from
        now on, and only the robots' publications kept (those received before are checked now)."""
        self._questions = {q.qid: q for q in questions}
        if robots is not None:
            self._robots = frozenset(robots)
            self._senders = {name: r for name, r in self._senders.items() if name in self._robots}
        for sender in self._senders.values():
            for seq, msg in list(sender.received.items()):
                if not self._valid(msg):
                    sender.forget(seq)
            sender.reset()

    def _record(self, sender: str) -> SenderRecord | None:
        """``sender``'s record; None (counted) for a robot that is not in the episode."""
        record = self._senders.get(sender)
        if record is not None:
            return record
        if (self._robots is not None and sender not in self._robots) or len(self._senders) >= MAX_SENDERS:
            self.warnings.warn("stranger", "dropped a publication of %s, which is not a robot of the episode", sender)
            return None
        return self._senders.setdefault(sender, SenderRecord())

    def sender(self, name: str) -> SenderRecord:
        """``name``'s record (a name the caller trusts: an observation's or a history's)."""
        return self._senders.setdefault(name, SenderRecord())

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
        live, where = bool(where), where or f"{sender}/history"
        if self._dropped_early(payload, sender, where, live, prev):
            return
        msg = self._decoded(payload, sender, where)
        record = self._record(sender) if msg is not None else None
        if msg is None or record is None or msg.seq <= record.used_up_to:
            return
        if not record.in_window(msg.seq):
            self._beyond_window(sender, msg.seq, where)
            return
        if addressee(msg) not in (None, self.me):  # recovered from a history: not for this robot
            if msg.seq not in record.received:
                record.skip(msg.seq, msg.seq + 1)
                self._arrived.set()
            return
        if record.over_budget(msg.seq, len(payload)):
            for seq in record.make_room(msg.seq, len(payload)):
                self.warnings.warn("over-budget", "dropped %s's held seq %d for its seq %d", sender, seq, msg.seq)
            if record.over_budget(msg.seq, len(payload)):
                self._over_budget(sender, msg.seq, where, record)
                return
        if not record.keep(msg.seq, payload, msg):
            self.warnings.warn(
                "conflict", "dropped %s's seq %d on %s: it differs from the one received first", sender, msg.seq, where
            )
            return
        if prev is not None:
            record.skip(prev + 1, msg.seq)
        self._arrived.set()

    def _dropped_early(self, payload: bytes, sender: str, where: str, live: bool, prev: int | None) -> bool:
        """Whether ``payload`` is done with for its seq alone, read from its header before it
        is decoded: used already, beyond the window, held already with these very bytes (a
        replay: only its meta's claim is taken, as it would be after decoding), or, ``live``
        (a sample, not a history's), past the held budget with nothing to make room. So a
        flood of large publications at such seqs costs microseconds each, not a decode of
        milliseconds each."""
        head = peek(payload)
        record = self._senders.get(sender)
        if head is None or record is None or head[:2] != (self.run, sender) or sender == self.me:
            return False
        seq = head[2]
        if seq <= record.used_up_to:
            return True
        if not record.in_window(seq):
            self._beyond_window(sender, seq, where)
            return True
        if seq in record.received and record.digests.get(seq) == digest(payload):
            if prev is not None:
                record.skip(prev + 1, seq)
            self._arrived.set()
            return True
        if live and record.over_budget(seq, len(payload)) and not record.can_make_room(seq):
            self._over_budget(sender, seq, where, record)
            return True
        return False

    def _beyond_window(self, sender: str, seq: int, where: str) -> None:
        self.warnings.warn(
            "beyond-window",
            "dropped %s's seq %d on %s: beyond %d seqs past the last one accounted for",
            sender,
            seq,
            where,
            SEQ_WINDOW,
        )

    def _over_budget(self, sender: str, seq: int, where: str, record: SenderRecord) -> None:
        self.warnings.warn(
            "over-budget",
            "dropped %s's seq %d on %s: %d publications (%d bytes) of it are held already",
            sender,
            seq,
            where,
            len(record.received),
            record.held_bytes,
        )

    def _decoded(self, payload: bytes, sender: str, where: str) -> Envelope | None:
        """The publication of ``sender`` (of this run, valid); None (counted) when it is not."""
        try:
            msg = decode_any(payload)
        except SchemaError as exc:
            self.warnings.warn("malformed", "dropped a malformed publication on %s: %s", where, exc)
            return None
        if not isinstance(msg, Envelope) or msg.run != self.run or sender == self.me:
            return None
        if msg.sender != sender:
            self.warnings.warn(
                "forged", "dropped a publication on %s that claims to be from %s (forged?)", where, msg.sender
            )
            return None
        return msg if self._valid(msg) else None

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
        return {s: m for s, m in marks.items() if self.sender(s).contiguous() < m}

    def missing_seqs(self, marks: dict[str, int]) -> dict[str, list[int]]:
        """Per sender, the seqs up to its mark that have not arrived."""
        out = {}
        for name, mark in self._missing(marks).items():
            sender = self._senders[name]
            out[name] = [s for s in range(sender.frontier + 1, mark + 1) if not sender.known(s)]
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
        record = self.sender(sender)
        record.skip_seqs(s for s in seqs if s not in record.received)
        if seqs:
            self._arrived.set()

    def take(self, marks: dict[str, int] | None) -> list[Envelope]:
        """Publications up to the marks (everything received when ``marks`` is None)."""
        out: list[Envelope] = []
        for name in sorted(self._senders):
            sender = self._senders[name]
            limit = max(sender.received, default=-1) if marks is None else marks.get(name, sender.used_up_to)
            out.extend(sender.used(limit))
        return out


def dropped_line(counts: dict[str, int], overrun: int) -> str:
    """What an inbox dropped of partners' publications, by kind (docs/security.md), and the
    samples the bus dropped with the loop too far behind (``overrun``); "" when nothing was."""
    every = {**counts, **({"overrun": overrun} if overrun else {})}
    if not every:
        return ""
    kinds = ", ".join(f"{kind} {n}" for kind, n in sorted(every.items()))
    return f"{counted(sum(every.values()), 'publication')} of partners: {kinds}"
