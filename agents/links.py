"""Addressed publications and the seqs a receiver is not sent (docs/architecture.md, "Key expressions").

A robot numbers all its publications with one ``seq`` (the sim charges time by it and an
observation's marks name it), but a message or a shared answer goes to its receiver only
(``robot/<sender>/message/<receiver>``). So that a receiver can tell a seq that was not
for it from one that was lost, every publication carries, after its send stamp
(:attr:`commcp_runtime.bus.Sample.meta`), the seq of the sender's previous publication
for that receiver ("prev"): the seqs between are not for it.

The meta is a :class:`~commcp_runtime.schema.PublicationMeta`:

* on an addressed publication (one receiver), ``prev`` is the receiver's;
* on a publication for every robot (request, status), ``prev`` is the previous publication
  for every robot, and ``sent_to`` / ``sent_seqs`` name each robot sent an addressed one
  since and the last one's seq (its prev instead).

Every observation's mark of a sender is at most the seq of a status or request that sender
published before the action behind the mark, so the prev it carries proves the gaps
below the mark. Publications recovered from a ``history`` come without meta: the reply
holds every seq of the span, and those addressed to another robot count as not sent.
"""

from __future__ import annotations

from commcp_runtime.errors import SchemaError
from commcp_runtime.schema import Envelope, PublicationMeta
from commcp_runtime.schema.publications import addressee as addressee


class Addressing:
    """A sender's previous publication for each receiver, to stamp on the next one."""

    def __init__(self) -> None:
        self.last_all = -1  # the last publication for every robot
        self.last_to: dict[str, int] = {}  # per receiver, its last addressed publication

    def prev(self, rid: str) -> int:
        return max(self.last_all, self.last_to.get(rid, -1))

    def meta(self, seq: int, to: str | None) -> bytes:
        """The meta of publication ``seq`` (for ``to``, or every robot when None); records it."""
        if to is not None:
            out = PublicationMeta(prev=self.prev(to))
            self.last_to[to] = seq
            return out.to_bytes()
        since = sorted((rid, s) for rid, s in self.last_to.items() if s > self.last_all)
        out = PublicationMeta(
            prev=self.last_all, sent_to=tuple(r for r, _ in since), sent_seqs=tuple(s for _, s in since)
        )
        self.last_all = seq
        return out.to_bytes()

    def restore(self, own: list[tuple[int, Envelope]]) -> None:
        """Take over a predecessor's bookkeeping from its publications (a restarted agent)."""
        for seq, msg in sorted(own, key=lambda p: p[0]):
            to = addressee(msg)
            if to is None:
                self.last_all = max(self.last_all, seq)
            else:
                self.last_to[to] = max(self.last_to.get(to, -1), seq)


def prev_for(meta: bytes, me: str) -> int | None:
    """The sender's publication for ``me`` before this one, from a sample's meta; None if there is none to read."""
    try:
        return PublicationMeta.from_bytes(meta).prev_for(me)
    except SchemaError:
        return None
