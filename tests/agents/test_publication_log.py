"""A robot's own publications without a bus: seqs, addressing, the history it serves, a restore."""

from __future__ import annotations

from agents.publication_log import PublicationLog
from commcp_runtime import keys
from commcp_runtime.schema import PublicationMeta
from commcp_runtime.schema.publications import unpack_history_skips
from tests.agents.helpers import r0_answer, r0_message
from tests.fakes import messages


def filled() -> PublicationLog:
    """r0's log: a request (seq 0, for everyone), a message to r1 (1), an answer to r1 (2)."""
    log = PublicationLog("t", "r0")
    for topic, msg in (
        ("request", messages.request(sender="r0")),
        ("message", r0_message(0)),
        ("answer", r0_answer(0)),
    ):
        log.stamp(topic, msg)
    return log


def test_each_publication_gets_the_next_seq_and_its_addressed_key() -> None:
    log = PublicationLog("t", "r0")
    first = log.stamp("request", messages.request(sender="r0"))
    second = log.stamp("message", r0_message(0))
    assert (first.seq, second.seq, log.seq) == (0, 1, 2)
    assert first.key == keys.robot_topic("t", "r0", "request") and second.key.endswith("/r1")
    assert PublicationMeta.from_bytes(second.meta).prev == 0  # the request (seq 0) was for r1 too


def test_the_history_serves_each_asker_what_was_for_it() -> None:
    log = filled()
    assert log.answer_seqs == {2}
    for_r1, skipped_r1 = unpack_history_skips(log.history("r1", 0, 9))
    for_r2, skipped_r2 = unpack_history_skips(log.history("r2", 0, 9))
    record, skipped_sim = unpack_history_skips(log.history(keys.RECORD_ASKER, 0, 9))
    assert (len(for_r1), skipped_r1) == (3, [])
    assert (len(for_r2), skipped_r2) == (1, [1, 2])
    assert (len(record), skipped_sim) == (3, [])


def test_a_restored_log_serves_the_recorded_publications_and_numbers_on() -> None:
    old = filled()
    payloads = [payload for _, payload, _ in old.sent.values()]
    rejoin = messages.rejoin(payloads, comm_seq=2)
    new = PublicationLog("t", "r0")
    own = new.restore(rejoin)
    assert [s for s, _ in own] == [0, 1, 2] and new.seq == 3 and new.answer_seqs == {2}
    assert new.history("r1", 0, 9) == old.history("r1", 0, 9)
    assert PublicationMeta.from_bytes(new.stamp("message", r0_message(0)).meta).prev == 2
