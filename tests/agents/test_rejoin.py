"""A restarted agent takes back what its predecessor did, and waits loudly for publications."""

from __future__ import annotations

import asyncio
import logging

import pytest

from agents.agent import AgentBrain
from agents.inbox import Inbox, Recovered, seq_ranges
from agents.methods import METHODS
from agents.process import AgentProcess
from agents.seeds import Streams
from commcp_runtime import keys
from commcp_runtime.config import AgentConfig, RunConfig
from commcp_runtime.schema import AnswerRecord, CalibratedMessage, HistoryQuery, SharedAnswer
from commcp_runtime.schema.publications import pack_history, unpack_history
from tests.fakes import MemoryNetwork, messages
from tests.fakes.messages import request, span

from .helpers import episode
from .helpers import r0_answer as answer
from .helpers import r0_message as message


def brain() -> AgentBrain:
    return AgentBrain(
        "r0",
        episode(),
        AgentConfig(),
        METHODS["commcp"],
        vision=None,  # type: ignore[arg-type]
        judge=None,
        thresholds=None,
        streams=Streams("tiny", 0, "r0"),
        use_tsdf=False,
    )


def test_restore_takes_back_committed_answers_and_what_was_sent() -> None:
    b = brain()
    b.restore((AnswerRecord(qid="q0", letter="C", answered_by="r1", confidence=0.93),), [message(1), answer(2)], 9.0)
    assert b.book.accepted["q0"].letter == "C" and b.book.accepted["q0"].by == "r1"
    assert b.book.commit() == ()  # committed already: not sent to the sim again
    assert b.book.own_open() == []
    assert (7, "q1") in b.sent_pairs and b.messages_sent == 1  # new_objects_only: not sent again
    assert "q1" in b.book.shared  # the partner's question already answered


def test_a_restarted_process_serves_its_restored_publications_and_numbers_on() -> None:
    req = request(0, "r0", qid="q0", target="pillow")
    payloads = [req.to_bytes(), message(1).to_bytes(), answer(2).to_bytes()]
    rejoin = messages.rejoin(payloads, comm_seq=1)

    async def scenario() -> None:
        proc = AgentProcess(RunConfig(run="t"), "r0", MemoryNetwork().open().as_bus())
        own = proc._restore_publications(rejoin)
        assert proc.seq == 3 and [s for s, _ in own] == [0, 1, 2]
        assert unpack_history(await proc.serve_history("commcp/t/robot/r0/history/sim", span(1, 5))) == payloads[1:]
        assert proc.publish("status", req) == 3
        b = brain()
        b.restore((), [m for _, m in own], 3.0)
        proc._carry = [s for s, m in own if s > rejoin.comm_seq and isinstance(m, CalibratedMessage | SharedAnswer)]
        assert proc.action(3, "move", 3.0, None, b, [4], 4).message_seqs == (2, 4)  # the orphan is charged

    asyncio.run(scenario())


def test_seq_ranges() -> None:
    assert seq_ranges([9, 3, 4, 5]) == "3..5, 9" and seq_ranges([]) == ""


def test_waiting_for_publications_says_what_it_waits_for_and_gives_up_at_the_limit(
    caplog: pytest.LogCaptureFixture,
) -> None:
    async def recover(_sender: str, _first: int, _last: int) -> Recovered:
        return [], []

    async def scenario() -> tuple[dict[str, int], str]:
        inbox = Inbox("r0", "t", recover)
        inbox.on_payload(request(0, "r1").to_bytes(), "r1")
        missing = await inbox.wait_for({"r1": 3}, timeout=0.5, info_every=0.2)
        return missing, inbox.describe({"r1": 3})

    with caplog.at_level(logging.INFO, logger="agents.inbox"):
        missing, described = asyncio.run(scenario())
    assert missing == {"r1": 3} and described == "r1's seqs 1..3"
    assert any("r0 waits for r1's seqs 1..3" in r.message for r in caplog.records)


def recover_from(payloads: list[bytes], span: tuple[int, int], history: list[bytes] | bytes | None) -> list[bytes]:
    """r1 recovers r0's publications ``span``: the sim's record holds ``payloads``; r0's own
    ``history`` is absent (``None``) or answers with ``history`` whatever it is asked (given
    as bytes: that reply as it is)."""

    async def record(_key: str, wanted: bytes) -> bytes:
        span = HistoryQuery.from_bytes(wanted)
        return pack_history(payloads[span.first : span.last + 1])

    async def own_history(_key: str, _wanted: bytes) -> bytes:
        return history if isinstance(history, bytes) else pack_history(history or [])

    async def main() -> list[bytes]:
        network = MemoryNetwork()
        async with network.open() as sim_bus:
            sim_bus.queryable(keys.sim_history_all("t", "r0"), record)
            if history is not None:
                sim_bus.queryable(keys.robot_history_all("t", "r0"), own_history)
            async with network.open() as bus:
                payloads, skipped = await AgentProcess(RunConfig(run="t"), "r1", bus.as_bus()).recover("r0", *span)
                assert skipped == []
                return payloads

    return asyncio.run(main())


def test_a_gone_partners_publications_come_from_the_sims_record() -> None:
    """r0 finished and exited (no ``history`` queryable): r1, rejoining, gets r0's
    publications from the sim host's record instead."""
    payloads = [message(s).to_bytes() for s in range(3)]
    assert recover_from(payloads, (1, 2), history=None) == payloads[1:]


def test_a_partners_history_reply_that_is_no_history_counts_as_none() -> None:
    """r0's history answers in the old text form, no ``History``: a SchemaError, so r1
    asks the sim's record as if r0's history had not answered."""
    payloads = [message(s).to_bytes() for s in range(3)]
    assert recover_from(payloads, (1, 2), history=b"\x02\x00\x00\x00ab") == payloads[1:]


def test_a_restarted_partner_not_yet_rejoined_is_completed_from_the_sims_record() -> None:
    """r0 was restarted and waits for its rejoin reply: its ``history`` answers, but with
    only what it has (seq 1). r1 must not wait for it (r0's rejoin waits for r0's step in
    flight, which may wait for r1): what the history lacks comes from the sim's record."""
    payloads = [message(s).to_bytes() for s in range(4)]
    got = recover_from(payloads, (1, 3), history=payloads[1:2])
    assert sorted(set(got)) == sorted(payloads[1:])
