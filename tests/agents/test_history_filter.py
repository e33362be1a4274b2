"""History replies hold only what was published for the robot that asks (docs/security.md):
messages and answers addressed to another robot are named as left out, not served."""

from __future__ import annotations

import asyncio
import dataclasses

import pytest

from agents.inbox import Inbox, Recovered
from agents.process import AgentProcess
from commcp_runtime import keys
from commcp_runtime.config import RunConfig
from commcp_runtime.errors import CommCPError
from commcp_runtime.schema import CalibratedMessage, Envelope
from commcp_runtime.schema.publications import (
    Published,
    decode_any,
    history_entry,
    history_for,
    pack_history,
    unpack_history_skips,
)
from sim_host.faults import PublicationRecord
from tests.agents.helpers import r0_answer as answer
from tests.agents.helpers import r0_message as message
from tests.fakes import MemoryNetwork
from tests.fakes.messages import request as make_request
from tests.fakes.messages import span


def to(msg: CalibratedMessage, recipient: str, seq: int) -> bytes:
    return dataclasses.replace(msg, recipient=recipient, seq=seq).to_bytes()


def request(seq: int) -> bytes:
    return make_request(seq, "r0", qid="q0").to_bytes()


def published() -> list[tuple[int, bytes]]:
    """r0's seqs 0..4: a request (for all), a message to r2, a message to r1, an answer for
    r1's question, a message to r2."""
    m = message(0)
    return [(0, request(0)), (1, to(m, "r2", 1)), (2, to(m, "r1", 2)), (3, answer(3).to_bytes()), (4, to(m, "r2", 4))]


def entries(items: list[tuple[int, bytes]]) -> list[Published]:
    """History entries as a publisher keeps them: each addressee read from the decoded message."""
    out = [history_entry(payload, msg) for _, payload in items if isinstance(msg := decode_any(payload), Envelope)]
    assert [seq for seq, _, _ in out] == [seq for seq, _ in items]
    return out


def test_an_entry_names_the_one_robot_a_publication_is_for() -> None:
    assert [to for _, _, to in entries(published())] == [None, "r2", "r1", "r1", "r2"]


def test_the_packed_history_names_the_seqs_it_leaves_out() -> None:
    blob = pack_history([b"ab", b"", b"c"], [5, 2**40])
    assert unpack_history_skips(blob) == ([b"ab", b"", b"c"], [5, 2**40])


def test_a_reply_holds_what_was_for_the_asker_and_everything_for_the_record() -> None:
    items = published()
    assert unpack_history_skips(history_for("r1", entries(items))) == ([items[0][1], items[2][1], items[3][1]], [1, 4])
    assert unpack_history_skips(history_for("r2", entries(items))) == ([items[0][1], items[1][1], items[4][1]], [2, 3])
    assert unpack_history_skips(history_for(keys.RECORD_ASKER, entries(items))) == ([p for _, p in items], [])


def test_the_asker_is_the_last_chunk_of_the_key_and_must_be_a_robot_id() -> None:
    assert keys.history_asker(keys.robot_history("t", "r0", "r1")) == "r1"
    assert keys.history_asker(keys.sim_history("t", "r0", keys.RECORD_ASKER)) == keys.RECORD_ASKER
    with pytest.raises(CommCPError):
        keys.robot_history("t", "r0", "*")
    with pytest.raises(CommCPError):
        keys.history_asker("commcp/t/robot/r0/history/r$")


def test_a_robot_serves_its_history_to_each_asker_filtered() -> None:
    async def scenario() -> tuple[Recovered, Recovered]:
        proc = AgentProcess(RunConfig(run="t"), "r0", MemoryNetwork().open().as_bus())
        proc.log.sent = {entry[0]: entry for entry in entries(published())}
        proc.log.seq = 5
        r1 = unpack_history_skips(await proc.serve_history(keys.robot_history("t", "r0", "r1"), span(1, 9)))
        sim = unpack_history_skips(
            await proc.serve_history(keys.robot_history("t", "r0", keys.RECORD_ASKER), span(0, 4))
        )
        return r1, sim

    (r1_payloads, r1_skipped), (sim_payloads, sim_skipped) = asyncio.run(scenario())
    assert r1_skipped == [1, 4] and len(r1_payloads) == 2
    assert sim_skipped == [] and len(sim_payloads) == 5


def test_an_inbox_completes_from_a_filtered_reply() -> None:
    """r1 missed r0's seqs 1..4; the reply serves 2 and 3 and names 1 and 4 as not for r1:
    the marks are met, and only what was for r1 is handed out."""
    items = dict(published())

    async def recover(_sender: str, first: int, last: int) -> Recovered:
        return unpack_history_skips(history_for("r1", entries([(s, items[s]) for s in range(first, last + 1)])))

    async def scenario() -> tuple[dict[str, int], list[int]]:
        inbox = Inbox("r1", "t", recover)
        inbox.on_payload(items[0], "r0")
        missing = await inbox.wait_for({"r0": 4}, timeout=5.0)
        return missing, [m.seq for m in inbox.take({"r0": 4})]

    assert asyncio.run(scenario()) == ({}, [0, 2, 3])


def test_the_sims_record_keeps_each_addressee_and_serves_a_span() -> None:
    record = PublicationRecord("t", ["r0"])
    for _, payload in published():
        record.add(keys.robot_topic("t", "r0", "request"), payload)  # the record keys by sender only
    assert record.entries("r0") == entries(published())
    assert record.payloads("r0") == [payload for _, payload in published()]
