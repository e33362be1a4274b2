"""The runtime's own payloads around the publications (**contract**): what a ``history``
queryable is asked and answers, what the ``view`` and ``rejoin`` queryables are asked, and
the meta a publication carries after its send stamp (docs/architecture.md, Key expressions).

They are :class:`~commcp_runtime.schema.codec.Message` s like every other payload (the
codec's layout, a ``SCHEMA`` name and version that the receiver checks) but no
:class:`~commcp_runtime.schema.records.Envelope`: they say nothing of their own run,
sender or time, which their key (or the publication they travel with) already says.
A list of payloads travels as two arrays, the payloads back to back and their sizes
(:func:`packed`, :func:`unpacked`), in a :class:`History` and in ``Rejoin.publications``.
"""

from __future__ import annotations

import string
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from commcp_runtime.errors import SchemaError
from commcp_runtime.schema.codec import Message, array, items, num
from commcp_runtime.schema.codec import text as txt

MAX_SEQ = 2**53  # a publication's seq (``Envelope.seq``)
MAX_ROBOTS = 256  # an episode's robots (``EpisodeSpec.robots``)
MAX_NONCE = 64
_HEX = frozenset(string.hexdigits)


def packed(payloads: Sequence[bytes]) -> tuple[np.ndarray, np.ndarray]:
    """``payloads`` as the two arrays they travel as: the bytes back to back, and the sizes."""
    data = np.frombuffer(b"".join(payloads), dtype=np.uint8)
    return data, np.array([len(p) for p in payloads], dtype=np.uint32)


def check_packed(data: np.ndarray, sizes: np.ndarray, path: str) -> None:
    """SchemaError unless ``sizes`` add up to exactly the bytes of ``data``."""
    total = int(sizes.sum(dtype=np.int64))
    if total != data.size:
        raise SchemaError(f"{path}: the sizes add up to {total} bytes, the payloads hold {data.size}")


def unpacked(data: np.ndarray, sizes: np.ndarray) -> list[bytes]:
    """The payloads :func:`packed` made the two arrays of."""
    raw = data.tobytes()
    ends = np.cumsum(sizes, dtype=np.int64).tolist()
    return [raw[start:end] for start, end in zip([0, *ends][:-1], ends, strict=True)]


@dataclass(frozen=True, kw_only=True)
class HistoryQuery(Message):
    """What a ``history`` queryable is asked for: the seqs ``first..last`` (inclusive; none
    when ``last < first``)."""

    SCHEMA: ClassVar[str] = "commcp.HistoryQuery/1"
    first: int = num(0, MAX_SEQ)
    last: int = num(-1, MAX_SEQ)


@dataclass(frozen=True, kw_only=True)
class History(Message):
    """A ``history`` reply: the publications of the span held for the asker (``payloads``
    back to back, ``sizes`` their lengths, in seq order) and the seqs of the span that were
    published for another robot, left out (``skipped``)."""

    SCHEMA: ClassVar[str] = "commcp.History/1"
    payloads: np.ndarray = array("uint8", 1)
    sizes: np.ndarray = array("uint32", 1)
    skipped: np.ndarray = array("int64", 1)

    def check(self) -> None:
        check_packed(self.payloads, self.sizes, "sizes")
        if self.skipped.size and (int(self.skipped.min()) < 0 or int(self.skipped.max()) > MAX_SEQ):
            raise SchemaError(f"skipped: every seq must be in 0..{MAX_SEQ}")

    @classmethod
    def of(cls, payloads: Sequence[bytes], skipped: Iterable[int] = ()) -> History:
        data, sizes = packed(payloads)
        return cls(payloads=data, sizes=sizes, skipped=np.array(list(skipped), dtype=np.int64))

    def publications(self) -> list[bytes]:
        return unpacked(self.payloads, self.sizes)

    def skipped_seqs(self) -> list[int]:
        return [int(s) for s in self.skipped.tolist()]


@dataclass(frozen=True, kw_only=True)
class ViewQuery(Message):
    """What ``sim/robot/<rid>/view`` is asked for: the robot's past observation ``index``."""

    SCHEMA: ClassVar[str] = "commcp.ViewQuery/1"
    index: int = num(0, 2**31)


@dataclass(frozen=True, kw_only=True)
class RejoinQuery(Message):
    """What ``sim/robot/<rid>/rejoin`` is asked with: the asking agent process' instance
    nonce (hex, drawn at its start; empty for none), so the sim can tell a restart."""

    SCHEMA: ClassVar[str] = "commcp.RejoinQuery/1"
    instance: str = txt(MAX_NONCE)

    def check(self) -> None:
        if not set(self.instance) <= _HEX:
            raise SchemaError(f"instance: not a hex nonce: {self.instance!r}")


@dataclass(frozen=True, kw_only=True)
class PublicationMeta(Message):
    """What a robot's publication carries after its send stamp (``Sample.meta``): the seq of
    the sender's previous publication for the receiver, so that the seqs between count as
    not sent to it (``agents/links.py``).

    An addressed publication carries its receiver's ``prev``. One for every robot carries as
    ``prev`` the previous publication for every robot, and names in ``sent_to`` the robots
    sent an addressed one since, ``sent_seqs`` the seq of the last one to each: that is
    their prev instead.
    """

    SCHEMA: ClassVar[str] = "commcp.PublicationMeta/1"
    prev: int = num(-1, MAX_SEQ)
    sent_to: tuple[str, ...] = items(MAX_ROBOTS, empty=True, ident=True)
    sent_seqs: tuple[int, ...] = items(MAX_ROBOTS, empty=True, lo=0, hi=MAX_SEQ)

    def check(self) -> None:
        if len(self.sent_seqs) != len(self.sent_to):
            raise SchemaError(f"sent_seqs: one per robot of sent_to ({len(self.sent_to)}), got {len(self.sent_seqs)}")
        if len(set(self.sent_to)) != len(self.sent_to):
            raise SchemaError("sent_to: a robot named twice")

    def prev_for(self, rid: str) -> int:
        """The sender's publication for ``rid`` before this one (-1: none)."""
        for to, seq in zip(self.sent_to, self.sent_seqs, strict=True):
            if to == rid:
                return seq
        return self.prev
