"""What one sender can make a receiver keep is bounded, whatever its seqs and metas claim
(agents.seqranges; docs/security.md, "Bounds")."""

from __future__ import annotations

import asyncio
import tracemalloc

import pytest

from agents import inbox as inbox_module
from agents import seqranges
from agents.inbox import MAX_SENDERS, Inbox
from agents.links import addressee
from agents.seqranges import SeqRanges
from commcp_runtime import keys
from commcp_runtime.bus import Sample
from commcp_runtime.schema import CalibratedMessage, Envelope, Request, SeenObject, SharedAnswer, Status
from commcp_runtime.schema.publications import decode_any, peek
from tests.fakes import messages

from .test_links import meta, sample, stream

MB = 1 << 20


def status(seq: int, sender: str = "r2") -> Status:
    return messages.status(seq, sender)


def big(seq: int, sender: str = "r2") -> CalibratedMessage:
    """A 50 kB message (256 objects twice, a 4 kB text), the largest the schema lets through."""
    objs = tuple(SeenObject(category="tv", colour="red", position=(1.0, 2.0), probability=0.9, instance_id=i)
                 for i in range(256))  # fmt: skip
    return CalibratedMessage(
        run="t", sender=sender, seq=seq, sim_time=0.0, recipient="r0", qid="q1", target="tv",
        relevant=objs, possible_targets=objs, position=(0.0, 0.0), text="x" * 4096, filter="conformal",
    )  # fmt: skip


def flooded(floods: list[Sample]) -> tuple[Inbox, int, list[Envelope]]:
    """r0's inbox after r1's honest stream with ``floods`` interleaved: the bytes the floods
    left allocated, and what r0 takes of r1's stream."""
    inbox = Inbox("r0", "t")
    inbox.expect((), ["r0", "r1", "r2"])
    honest = [sample(p, m) for p, m in stream() if addressee(p) in (None, "r0")]
    tracemalloc.start()
    try:
        for i, flood in enumerate(floods):
            inbox.on_sample(flood)
            if i % (len(floods) // len(honest) + 1) == 0 and honest:
                inbox.on_sample(honest.pop(0))
        for rest in honest:
            inbox.on_sample(rest)
        held, _ = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert asyncio.run(inbox.wait_for({"r1": 6}, timeout=0.2)) == {}
    return inbox, held, inbox.take({"r1": 6})


def test_the_skip_flood_of_the_issue_costs_nothing_and_changes_nothing() -> None:
    """Statuses at seq 1e9 + k x 70,000 whose metas claim 65,536 skipped seqs each: before,
    4.7 MB per publication; now each is dropped as beyond the window."""
    key = keys.robot_topic("t", "r2", "status")
    floods = [Sample(key, status(10**9 + k * 70_000).to_bytes(), None, meta(10**9 + k * 70_000 - 65_537))
              for k in range(5_000)]  # fmt: skip
    inbox, held, got = flooded(floods)
    assert [p.seq for p in got] == [0, 1, 4, 6]
    assert inbox.counts["beyond-window"] == 5_000
    record = inbox.sender("r2")
    assert not record.received and len(record.skipped) == 0
    assert held < 1 * MB


@pytest.fixture
def small_bounds(monkeypatch: pytest.MonkeyPatch) -> None:
    """The bounds an eighth of their size (the floods that fill them run in a fraction of the time)."""
    for name in ("SEQ_WINDOW", "MAX_HELD", "MAX_HELD_BYTES"):
        monkeypatch.setattr(seqranges, name, getattr(seqranges, name) // 8)


@pytest.mark.usefixtures("small_bounds")
def test_a_skip_flood_inside_the_window_keeps_one_range_per_claim_at_most() -> None:
    """Every other seq, each claiming the 65,536 below it: ranges, not sets of seqs."""
    key = keys.robot_topic("t", "r2", "status")
    floods = [Sample(key, status(s).to_bytes(), None, meta(max(s - 65_537, -1)))
              for s in range(1, 4 * seqranges.SEQ_WINDOW, 2)]  # fmt: skip
    inbox, held, got = flooded(floods)
    assert [p.seq for p in got] == [0, 1, 4, 6]
    record = inbox.sender("r2")
    assert len(record.received) <= seqranges.MAX_HELD and len(record.skipped) <= seqranges.SEQ_WINDOW // 2
    assert inbox.counts["over-budget"] > 0 and inbox.counts["beyond-window"] > 0
    assert held < 2 * MB  # 2,048 held statuses of ~400 B decoded each


@pytest.mark.usefixtures("small_bounds")
def test_a_far_future_flood_of_large_messages_is_held_within_the_budget() -> None:
    key = keys.robot_topic("t", "r2", "message", "r0")
    payload_size = len(big(1).to_bytes())
    floods = [Sample(key, big(1 + 7 * k).to_bytes(), None, b"") for k in range(40)]
    inbox, held, got = flooded(floods)
    assert [p.seq for p in got] == [0, 1, 4, 6]
    record = inbox.sender("r2")
    assert (
        record.held_bytes <= seqranges.MAX_HELD_BYTES
        and len(record.received) == seqranges.MAX_HELD_BYTES // payload_size
    )
    assert inbox.counts["over-budget"] == 40 - len(record.received)
    assert held < 5 * seqranges.MAX_HELD_BYTES  # decoded publications take about 4x their payload


@pytest.mark.usefixtures("small_bounds")
def test_used_publications_free_the_budget() -> None:
    inbox = Inbox("r0", "t")
    key = keys.robot_topic("t", "r2", "message", "r0")
    n = seqranges.MAX_HELD_BYTES // len(big(0).to_bytes())
    for s in range(n + 1):
        inbox.on_sample(Sample(key, big(s).to_bytes(), None, meta(s - 1)))
    assert inbox.counts["over-budget"] == 1 and len(inbox.take({"r2": n - 1})) == n
    inbox.on_sample(Sample(key, big(n).to_bytes(), None, meta(n - 1)))
    assert [p.seq for p in inbox.take({"r2": n})] == [n]


def test_strangers_are_not_kept() -> None:
    inbox = Inbox("r0", "t")
    for i in range(MAX_SENDERS + 10):
        inbox.on_sample(sample(status(0, f"x{i}"), b"-1;"))
    assert inbox.counts["stranger"] == 10
    inbox.expect((), ["r0", "r1"])
    inbox.on_sample(sample(status(0, "x1"), b"-1;"))
    inbox.on_sample(sample(status(0, "r1"), b"-1;"))
    assert inbox.counts["stranger"] == 11 and [p.sender for p in inbox.take(None)] == ["r1"]


def test_seq_ranges_merge_and_forget() -> None:
    r = SeqRanges()
    for first, end in ((10, 20), (30, 40), (20, 30), (5, 6), (50, 50), (35, 45)):
        r.add(first, end)
    assert list(zip(r.starts, r.ends, strict=True)) == [(5, 6), (10, 45)]
    assert 5 in r and 6 not in r and 44 in r and 45 not in r and r.run_end(12) == 45 and r.run_end(7) == 7
    r.add_all([1, 2, 3, 7, 46])
    assert list(zip(r.starts, r.ends, strict=True)) == [(1, 4), (5, 6), (7, 8), (10, 45), (46, 47)]
    r.drop_below(12)
    assert list(zip(r.starts, r.ends, strict=True)) == [(12, 45), (46, 47)]


@pytest.mark.usefixtures("small_bounds")
def test_a_full_budget_makes_room_for_lower_seqs() -> None:
    """A flood at seqs the sender has not reached fills the held budget; the sender's own
    publications, at lower seqs, still get in (the highest held are dropped for them)."""
    inbox = Inbox("r0", "t")
    key = keys.robot_topic("t", "r2", "message", "r0")
    n = seqranges.MAX_HELD_BYTES // len(big(0).to_bytes())
    for s in range(1000, 1000 + 2 * n):
        inbox.on_sample(Sample(key, big(s).to_bytes(), None, b""))
    record = inbox.sender("r2")
    assert sorted(record.received) == list(range(1000, 1000 + n)) and inbox.counts["over-budget"] == n
    for s in range(5):
        inbox.on_sample(Sample(key, big(s).to_bytes(), None, meta(s - 1)))
    assert [p.seq for p in inbox.take({"r2": 4})] == [0, 1, 2, 3, 4]
    assert sorted(record.received) == list(range(1000, 1000 + n - 5)) and inbox.counts["over-budget"] == n + 5


def no_decoding(payload: bytes) -> None:
    raise AssertionError("decoded")


@pytest.mark.usefixtures("small_bounds")
def test_what_is_dropped_for_its_seq_is_never_decoded(monkeypatch: pytest.MonkeyPatch) -> None:
    """A large message beyond the window, at a seq already used, held already (the same bytes
    again) or past the held budget is done with from its header (``peek``): what a flood of
    them costs does not grow with their size."""
    inbox = Inbox("r0", "t")
    inbox.expect((), ["r0", "r1", "r2"])
    key = keys.robot_topic("t", "r2", "message", "r0")
    n = seqranges.MAX_HELD_BYTES // len(big(1).to_bytes())
    for s in range(1, n + 1):
        inbox.on_sample(Sample(key, big(s).to_bytes(), None, b""))
    assert [p.seq for p in inbox.take({"r2": 1})] == [1]
    inbox.on_sample(Sample(key, big(n + 1).to_bytes(), None, b""))  # the budget full again
    payloads = [big(10**9).to_bytes(), big(1).to_bytes(), big(2).to_bytes(), big(n + 5).to_bytes()]
    monkeypatch.setattr(inbox_module, "decode_any", no_decoding)
    for payload in payloads:
        inbox.on_sample(Sample(key, payload, None, b""))
    assert inbox.counts == {"beyond-window": 1, "over-budget": 1}
    assert sorted(inbox.sender("r2").received) == list(range(2, n + 2))


def test_peek_reads_what_decoding_reads() -> None:
    pubs: list[Envelope] = [
        status(7, "r1"),
        big(2**40),
        Request(run="run-1.a", sender="r_2", seq=0, sim_time=1.0, qid="q1", question="where?",
                target_categories=("tv",)),
        SharedAnswer(run="t", sender="r1", seq=12, sim_time=0.0, owner="r0", qid="q0", letter="A",
                     confidence=0.9, probabilities=(0.9, 0.1), relevance=0.5),
    ]  # fmt: skip
    for pub in pubs:
        payload = pub.to_bytes()
        msg = decode_any(payload)
        assert isinstance(msg, Envelope) and peek(payload) == (msg.run, msg.sender, msg.seq)
    assert peek(b'CCP1\x10\x00\x00\x00{"fields":{}}') is None  # not as the codec writes a header
    assert peek(status(1).to_bytes().replace(b'"seq":1', b'"seq":01')) is None
