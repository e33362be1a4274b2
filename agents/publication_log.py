"""A robot's own publications without a bus: their seqs, addressing, and the history it serves.

Every publication gets the next seq; each is kept, with the robot it is addressed to, so a
partner that missed one (or the sim host's record) can ask the robot's ``history`` for it,
filtered to what was published for the asker. :class:`~agents.process.AgentProcess` puts
what :meth:`PublicationLog.stamp` returns on the bus.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from agents.links import Addressing, addressee
from agents.rejoin import restore_publications
from commcp_runtime import keys
from commcp_runtime.schema import Envelope, Rejoin, SharedAnswer
from commcp_runtime.schema.codec import Message
from commcp_runtime.schema.publications import Published, history_for


@dataclass(frozen=True)
class Stamped:
    """One publication ready for the bus: its seq, key, payload, schema and attachment."""

    seq: int
    key: str
    payload: bytes
    schema: str
    meta: bytes


class PublicationLog:
    """Own publications of robot ``rid`` in run ``run``, by seq."""

    def __init__(self, run: str, rid: str) -> None:
        self.run, self.rid = run, rid
        self.seq = 0  # the next publication's seq
        self.sent: dict[int, Published] = {}  # every publication, by seq, for partners that missed one
        self.addressing = Addressing()  # each receiver's previous publication (agents.links)
        self.answer_seqs: set[int] = set()  # seqs of own shared answers (charged, counted apart)

    def stamp(self, topic: str, msg: Message) -> Stamped:
        """``msg`` on ``topic`` with the next seq, kept for the history."""
        stamped = dataclasses.replace(msg, seq=self.seq)  # type: ignore[type-var]
        payload = stamped.to_bytes()
        to = addressee(stamped)
        seq = self.seq
        self.sent[seq] = (seq, payload, to)
        if isinstance(msg, SharedAnswer):
            self.answer_seqs.add(seq)
        key = keys.robot_topic(self.run, self.rid, topic, to)
        out = Stamped(seq, key, payload, stamped.SCHEMA, self.addressing.meta(seq, to))
        self.seq += 1
        return out

    def history(self, asker: str, first: int, last: int) -> bytes:
        """Own publications ``first..last`` for ``asker``: what was published for it
        (everything for the sim's record), the other seqs named as left out."""
        top = min(last, self.seq - 1)
        return history_for(asker, (self.sent[s] for s in range(first, top + 1) if s in self.sent))

    def restore(self, rejoin: Rejoin) -> list[tuple[int, Envelope]]:
        """Own publications the sim recorded, kept again; seq numbering goes on after them."""
        own = restore_publications(rejoin, self.rid, self.sent)
        self.addressing.restore(own)
        self.answer_seqs.update(s for s, pub in own if isinstance(pub, SharedAnswer))
        self.seq = max([self.seq, rejoin.comm_seq + 1, *(s + 1 for s, _ in own)])
        return own
