"""Seqs a receiver is not sent: the sender's metas, the inbox's skips, history recovery."""

from __future__ import annotations

import asyncio

import pytest

from agents.inbox import Inbox, Recovered, pack_history
from agents.links import Addressing, addressee, prev_for
from agents.seqranges import SEQ_WINDOW
from commcp_runtime import keys
from commcp_runtime.bus import Sample
from commcp_runtime.errors import SchemaError
from commcp_runtime.schema import CalibratedMessage, Envelope, PublicationMeta, Request, Status
from commcp_runtime.schema.publications import unpack_history_skips
from tests.fakes import messages
from tests.fakes.messages import request, status


def message(seq: int, to: str, sender: str = "r1") -> CalibratedMessage:
    """``sender``'s message ``seq`` to ``to``: a tv (instance ``seq + 1``) relevant to q1."""
    tv = messages.seen(seq + 1, position=(0.0, 0.0))
    return messages.message(seq, sender, to, relevant=(tv,), position=(0.0, 0.0))


def stream() -> list[tuple[Envelope, bytes]]:
    """r1's publications 0..6 with the metas :class:`Addressing` stamps on them."""
    pubs: list[Envelope] = [
        request(0),
        message(1, "r0"),
        message(2, "r2"),
        message(3, "r2"),
        status(4),
        message(5, "r2"),
        status(6),
    ]
    addressing = Addressing()
    return [(p, addressing.meta(p.seq, addressee(p))) for p in pubs]


def meta(prev: int, **sent: int) -> bytes:
    """The meta of a publication: ``prev``, and for one for every robot, ``rid=seq`` of those sent one since."""
    return PublicationMeta(prev=prev, sent_to=tuple(sent), sent_seqs=tuple(sent.values())).to_bytes()


def sample(pub: Envelope, meta: bytes) -> Sample:
    return Sample(keys.robot_topic("t", pub.sender, _topic(pub), addressee(pub)), pub.to_bytes(), None, meta)


def _topic(pub: Envelope) -> str:
    return {Request: "request", Status: "status"}.get(type(pub), "message")


def test_the_metas_name_each_receivers_previous_publication() -> None:
    metas = [m for _, m in stream()]
    assert metas == [meta(-1), meta(0), meta(0), meta(2), meta(0, r0=1, r2=3), meta(4), meta(4, r2=5)]
    assert [prev_for(m, "r0") for m in metas] == [-1, 0, 0, 2, 1, 4, 4]
    assert [prev_for(m, "r2") for m in metas] == [-1, 0, 0, 2, 3, 4, 5]
    assert prev_for(b"", "r0") is None and prev_for(b"0;r0=1", "r0") is None and prev_for(b"-1", "r0") is None
    below = meta(10).replace(b'"prev":10', b'"prev":-7')  # a well-formed header, out of range
    with pytest.raises(SchemaError, match="prev: must be >= -1"):
        PublicationMeta.from_bytes(below)
    assert prev_for(below, "r0") is None


def test_a_receiver_accounts_for_the_seqs_sent_to_others_without_asking() -> None:
    """r0 is sent 0, 1, 4, 6 (request, its message, the statuses): the metas prove 2, 3, 5
    were not for it, so the marks are met at once and nothing is recovered."""
    inbox = Inbox("r0", "t")  # no recover: a gap could never be filled
    for pub, meta in stream():
        if addressee(pub) in (None, "r0"):
            inbox.on_sample(sample(pub, meta))
    assert asyncio.run(inbox.wait_for({"r1": 6}, timeout=0.2)) == {}
    assert [p.seq for p in inbox.take({"r1": 3})] == [0, 1]
    assert [p.seq for p in inbox.take({"r1": 6})] == [4, 6]


def test_a_lost_publication_for_the_receiver_is_still_awaited() -> None:
    """r2 lost its message 3: status 4 says r2's previous one was 3, so 3 is missing, not skipped."""
    inbox = Inbox("r2", "t")
    for pub, meta in stream():
        if addressee(pub) in (None, "r2") and pub.seq != 3:
            inbox.on_sample(sample(pub, meta))
    assert asyncio.run(inbox.wait_for({"r1": 6}, timeout=0.2)) == {"r1": 6}
    assert inbox.missing_seqs({"r1": 6}) == {"r1": [3]}


def test_a_history_reply_fills_the_gaps_and_keeps_only_what_is_for_the_receiver() -> None:
    """A restarted r0 hears nothing live: it recovers r1's seqs 0..6 from a history that
    serves them all (an unfiltered reply); the messages to r2 count as not sent to r0 and are
    not handed out."""
    history = [pub.to_bytes() for pub, _ in stream()]

    async def recover(_sender: str, first: int, last: int) -> Recovered:
        return unpack_history_skips(pack_history(history[first : last + 1]))

    async def scenario() -> list[Envelope]:
        inbox = Inbox("r0", "t", recover)
        assert await inbox.wait_for({"r1": 6}, timeout=5.0) == {}
        return inbox.take({"r1": 6})

    got = asyncio.run(scenario())
    assert [p.seq for p in got] == [0, 1, 4, 6]
    assert all(addressee(p) in (None, "r0") for p in got)


def test_a_publication_received_after_a_false_skip_is_kept() -> None:
    inbox = Inbox("r0", "t")
    inbox.on_sample(sample(status(4), meta(0)))  # claims 1..3 were not for r0
    inbox.on_sample(sample(message(1, "r0"), meta(0)))
    assert [p.seq for p in inbox.take(None)] == [1, 4]


def test_a_meta_claiming_a_huge_gap_is_ignored() -> None:
    inbox = Inbox("r0", "t")
    inbox.on_sample(sample(status(SEQ_WINDOW + 10), meta(-1)))
    assert inbox.missing_seqs({"r1": 3}) == {"r1": [0, 1, 2, 3]}


def test_a_restarted_sender_goes_on_with_its_predecessors_bookkeeping() -> None:
    own = [(pub.seq, pub) for pub, _ in stream()]
    restored = Addressing()
    restored.restore(own)
    assert restored.prev("r0") == 6 and restored.prev("r2") == 6
    assert restored.meta(7, "r2") == meta(6) and restored.meta(8, None) == meta(6, r2=7)
    half = Addressing()
    half.restore(own[:4])  # up to message 3 to r2
    assert half.meta(4, None) == meta(0, r0=1, r2=3)
