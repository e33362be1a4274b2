"""Defence in depth in the application: what one peer can forge is dropped, counted and
revealed nothing by (docs/security.md). The router's access control is the first line; these
checks hold without it."""

from __future__ import annotations

import asyncio
import logging

import pytest

from agents.inbox import Inbox
from commcp_runtime.bus import Sample
from commcp_runtime.errors import CommCPError
from commcp_runtime.ratelimit import Throttled
from commcp_runtime.schema import QuestionSpec, SharedAnswer
from sim_host.process import STEP_REFUSED
from tests.fakes import messages
from tests.sim_host.test_rejoin_host import action, both_observe, started_host

RUN = "t"
QUESTIONS = (
    QuestionSpec(
        qid="q0",
        owner="r0",
        qtype="existence",
        text="Is there a tv?",
        choices=("yes", "no"),
        target_categories=("tv",),
        attribute="exists",
        room="living room",
    ),
)


def answer(letter: str, seq: int, sender: str = "r1", owner: str = "r0", qid: str = "q0", conf: float = 0.99) -> bytes:
    return messages.answer(
        seq,
        sender,
        owner,
        run=RUN,
        qid=qid,
        letter=letter,
        confidence=conf,
        probabilities=(conf, 1 - conf),
        relevance=0.9,
        sim_time=1.0,
    ).to_bytes()


def key(rid: str, topic: str = "answer") -> str:
    return f"commcp/{RUN}/robot/{rid}/{topic}"


def inbox() -> Inbox:
    box = Inbox("r0", RUN)
    box.expect(QUESTIONS)
    return box


def test_a_forged_shared_answer_under_r1s_key_with_r1s_real_seq_is_not_accepted() -> None:
    box = inbox()
    real = answer("A", 3)
    box.on_sample(Sample(key("r1"), real))
    box.on_sample(Sample(key("r1"), answer("B", 3)))  # the attacker replays r1's seq 3 with its own letter
    box.on_sample(Sample(key("r1"), real))  # an identical copy (a recovered one) is no conflict
    taken = box.take({"r1": 3})
    assert [(m.seq, m.letter) for m in taken if isinstance(m, SharedAnswer)] == [(3, "A")]
    assert box.counts == {"conflict": 1}


def test_a_letter_outside_the_questions_choices_is_dropped() -> None:
    box = inbox()
    box.on_sample(Sample(key("r1"), answer("D", 0)))  # q0 has two choices: A, B
    assert box.take(None) == [] and box.counts == {"invalid-answer": 1}
    box.on_sample(Sample(key("r1"), answer("A", 0)))  # the dropped one did not take seq 0
    assert [m.seq for m in box.take(None)] == [0]


@pytest.mark.parametrize(("owner", "qid"), [("r1", "q0"), ("r0", "q9")], ids=["wrong-owner", "unknown-question"])
def test_an_answer_that_does_not_fit_the_question_it_names_is_dropped(owner: str, qid: str) -> None:
    box = inbox()
    box.on_sample(Sample(key("r1"), answer("A", 0, owner=owner, qid=qid)))
    assert box.take(None) == [] and box.counts == {"invalid-answer": 1}


def test_answers_received_before_the_episodes_questions_are_checked_when_they_come() -> None:
    box = Inbox("r0", RUN)
    box.on_sample(Sample(key("r1"), answer("D", 0)))
    box.on_sample(Sample(key("r1"), answer("B", 1)))
    box.expect(QUESTIONS)
    assert [m.seq for m in box.take(None)] == [1] and box.counts == {"invalid-answer": 1}


def test_a_payload_whose_sender_is_not_the_robot_of_its_key_is_dropped_and_counted() -> None:
    box = inbox()
    box.on_sample(Sample(key("r1"), answer("A", 0, sender="r2")))  # r2's claim on r1's key
    box.on_sample(Sample(key("r2"), answer("A", 0, sender="r1")))  # r1's claim on r2's key
    box.on_payload(answer("A", 0, sender="r2"), "r1")  # from r1's history
    box.on_sample(Sample("commcp/t/sim/episode", answer("A", 0)))  # names no robot
    assert box.take(None) == [] and box.counts == {"forged": 3, "malformed": 1}


def test_malformed_publication_warnings_are_rate_limited_with_a_counter(caplog: pytest.LogCaptureFixture) -> None:
    box = inbox()
    with caplog.at_level(logging.WARNING, logger="agents.inbox"):
        for _ in range(1000):
            box.on_sample(Sample(key("r1"), b"garbage"))
    assert box.rejected == 1000
    lines = [r.getMessage() for r in caplog.records]
    assert len(lines) == 6, lines  # the first five, then one for the rest within 10 s
    assert "malformed: 6 so far" in lines[-1]


def test_throttled_logs_again_after_its_interval_naming_what_it_left_out(caplog: pytest.LogCaptureFixture) -> None:
    now = [0.0]
    throttled = Throttled(logging.getLogger("t.throttle"), burst=1, every_s=10.0, clock=lambda: now[0])
    with caplog.at_level(logging.WARNING, logger="t.throttle"):
        for i in range(30):
            now[0] = float(i)
            throttled.warn("x", "bad %d", i)
    lines = [r.getMessage() for r in caplog.records]
    assert lines[0] == "bad 0" and len(lines) == 4 and throttled.count("x") == 30
    assert lines[2].startswith("bad 11") and "9 not logged since the last line" in lines[2]


def test_other_publications_still_flow_in_order() -> None:
    box = inbox()
    req = messages.request(0, "r1", run=RUN)
    box.on_sample(Sample(key("r1", "request"), req.to_bytes()))
    box.on_sample(Sample(key("r1"), answer("B", 1)))
    assert [m.seq for m in box.take({"r1": 1})] == [0, 1] and box.counts == {}


def test_a_forged_action_reply_reveals_nothing() -> None:
    """A forged Action on r0's step key (r1's sender, another run, a wrong seq) is refused
    with the same words whatever the cause: no expected seq, no state, no observation."""

    async def scenario() -> None:
        host, bus, steps = await started_host(grace=30.0)
        try:
            await both_observe(steps)  # r0's next action is seq 1
            forged = [
                action("r1", 1, "stop"),  # r1 speaking for r0
                action("r0", 0 + 5, "stop"),  # a guess at r0's seq
                action("r0", 7, "observe"),
            ]
            for payload in forged:
                with pytest.raises(CommCPError) as refused:
                    await steps["r0"]("k", payload)
                assert str(refused.value) == STEP_REFUSED
                assert "1" not in str(refused.value)
            assert not host.episode.robots["r0"].finished and host._next_seq["r0"] == 1
            assert host._refused.counts == {"foreign": 1, "seq": 2}
        finally:
            await bus.close()

    asyncio.run(scenario())
