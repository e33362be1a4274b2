"""The inbox hands out partners' publications up to the marks, recovering missed ones."""

from __future__ import annotations

import asyncio

from agents.inbox import Inbox, Recovered, pack_history
from commcp_runtime.bus import Sample
from commcp_runtime.schema.publications import unpack_history_skips
from tests.fakes import messages


def request(seq: int, sender: str = "r1") -> bytes:
    return messages.request(seq, sender, qid=f"q{seq}").to_bytes()


def test_take_respects_marks_and_keeps_later_publications() -> None:
    inbox = Inbox("r0", "t")
    for seq in (0, 1, 2):
        inbox.on_sample(Sample("commcp/t/robot/r1/request", request(seq)))
    assert [m.seq for m in inbox.take({"r1": 1})] == [0, 1]
    assert [m.seq for m in inbox.take({"r1": 2})] == [2]
    assert inbox.take({"r1": 2}) == []


def test_own_and_foreign_run_publications_are_ignored() -> None:
    inbox = Inbox("r0", "t")
    inbox.on_sample(Sample("commcp/t/robot/r0/request", request(0, sender="r0")))
    inbox.on_sample(
        Sample(
            "commcp/other/robot/r1/status",
            messages.status(0, "r1", run="other").to_bytes(),
        )
    )
    inbox.on_sample(Sample("commcp/t/robot/r1/request", b"garbage"))
    assert inbox.take(None) == [] and inbox.rejected == 1


def test_missing_publications_are_recovered_from_the_senders_history() -> None:
    history = [request(seq) for seq in range(4)]
    asked: list[tuple[str, int, int]] = []

    async def recover(sender: str, first: int, last: int) -> Recovered:
        asked.append((sender, first, last))
        return unpack_history_skips(pack_history(history[first : last + 1]))

    async def scenario() -> list[int]:
        inbox = Inbox("r0", "t", recover)
        inbox.on_sample(Sample("commcp/t/robot/r1/request", history[0]))  # 1..3 were "lost"
        missing = await inbox.wait_for({"r1": 3}, timeout=5.0)
        assert missing == {}
        return [m.seq for m in inbox.take({"r1": 3})]

    assert asyncio.run(scenario()) == [0, 1, 2, 3]
    assert asked == [("r1", 1, 3)]
