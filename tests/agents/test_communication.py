from __future__ import annotations

import math

import numpy as np
import pytest

from agents.agent import AgentBrain
from agents.communication import Judgment, Selection, conformal_option, message_value, select_objects
from agents.conformal import Thresholds
from agents.methods import METHODS
from agents.prompts import message_text
from commcp_runtime.config import AgentConfig
from commcp_runtime.schema import CalibratedMessage, ObjectInfo, Request, SeenObject, SharedAnswer

from .helpers import episode

TH = Thresholds(a=0.6, b=0.8, eps1_a=0.4, eps1_b=0.18, n_a=50, n_b=50, model="m", backend="b")


def obj(i: int, cat: str) -> ObjectInfo:
    return ObjectInfo(
        instance_id=i, category=cat, colour="red", position=(float(i), 2.0, 0.5), room="bedroom 1", state="", pixels=100
    )


def brain(method: str = "commcp") -> AgentBrain:
    return AgentBrain(
        "r0",
        episode(),
        AgentConfig(method=method),
        METHODS[method],
        vision=None,  # type: ignore[arg-type]
        judge=None,
        thresholds=TH,
        rng=np.random.default_rng(0),
        use_tsdf=False,
    )


def test_template_is_filled_as_specified() -> None:
    text = message_text(["white bed", "red cushion"], "pillow", ["red pillow"], (3.24, 1.46))
    assert text == (
        "I see white bed, red cushion that may be relevant to your target pillow, and red pillow "
        "may be your target at (3.2, 1.5)."
    )


def test_message_value_formula() -> None:
    assert message_value(2, 1, 1.0, 10.0) == pytest.approx(math.log(12.0))
    assert message_value(1, 0, 1.0, 10.0) == pytest.approx(0.0)
    assert message_value(0, 0, 1.0, 10.0) == 0.0


def test_conformal_filter_uses_each_options_threshold() -> None:
    assert conformal_option(Judgment({"A": 0.65, "B": 0.3, "C": 0.05}), TH) == "A"
    assert conformal_option(Judgment({"A": 0.1, "B": 0.79, "C": 0.11}), TH) is None  # B needs 0.8
    assert conformal_option(Judgment({"A": 0.05, "B": 0.85}), TH) == "B"
    judged = [
        (obj(1, "pillow"), Judgment({"A": 0.9})),
        (obj(2, "bed"), Judgment({"B": 0.81})),
        (obj(3, "sink"), Judgment({"B": 0.5, "C": 0.5})),
    ]
    sel = select_objects(judged, "conformal", TH, np.random.default_rng(0))
    assert [o.instance_id for o in sel.targets] == [1] and [o.instance_id for o in sel.relevant] == [2]
    raw = select_objects(judged, "none", TH, np.random.default_rng(0))
    assert [o.instance_id for o in raw.relevant] == [2, 3]  # no-cp keeps the LLM's own B for the sink


def random_judged(rng: np.random.Generator) -> list[tuple[ObjectInfo, Judgment]]:
    """3-12 objects with random A-D probabilities, peaked enough that some pass TH."""
    n = int(rng.integers(3, 13))
    probs = rng.dirichlet([0.3] * 4, size=n)
    return [(obj(i + 1, "thing"), Judgment(dict(zip("ABCD", map(float, p), strict=True)))) for i, p in enumerate(probs)]


def counts(sel: Selection) -> tuple[int, int]:
    return len(sel.targets), len(sel.relevant)


def test_com_control_keeps_the_conformal_filters_a_and_b_counts() -> None:
    rng = np.random.default_rng(2024)
    mixed = 0
    for _ in range(40):
        judged = random_judged(rng)
        cp = select_objects(judged, "conformal", TH, np.random.default_rng(0))
        control = select_objects(judged, "random", TH, rng)
        assert counts(control) == counts(cp)
        ids = [o.instance_id for o in (*control.targets, *control.relevant)]
        assert len(set(ids)) == len(ids)  # distinct objects
        by_id = {o.instance_id: j for o, j in judged}
        assert all(control.probabilities[o.instance_id] == by_id[o.instance_id].p("A") for o in control.targets)
        assert all(control.probabilities[o.instance_id] == by_id[o.instance_id].p("B") for o in control.relevant)
        mixed += min(counts(cp)) > 0
    assert mixed >= 3  # the sets exercise messages with both options


def test_com_control_draws_its_objects_from_the_rng() -> None:
    judged = [(obj(i, "thing"), Judgment({"A": 0.05, "B": 0.05, "C": 0.9})) for i in range(1, 9)]
    judged[0] = (judged[0][0], Judgment({"A": 0.9, "B": 0.1}))
    judged[1] = (judged[1][0], Judgment({"A": 0.1, "B": 0.85}))
    picks = set()
    for seed in range(8):
        sel = select_objects(judged, "random", TH, np.random.default_rng(seed))
        assert counts(sel) == (1, 1)
        (target,), (relevant,) = sel.targets, sel.relevant
        picks.add((target.instance_id, relevant.instance_id))
    assert len(picks) > 1


def test_com_control_sends_nothing_and_draws_nothing_when_the_filter_keeps_nothing() -> None:
    judged = [(obj(i, "thing"), Judgment({"C": 0.9, "B": 0.1})) for i in range(1, 5)]
    rng = np.random.default_rng(0)
    before = rng.bit_generator.state
    assert counts(select_objects(judged, "random", TH, rng)) == (0, 0)
    assert rng.bit_generator.state == before


def test_received_message_updates_the_right_cells_with_the_formula() -> None:
    b = brain()
    msg = CalibratedMessage(
        run="t",
        sender="r1",
        seq=0,
        sim_time=1.0,
        recipient="r0",
        qid="q0",
        target="pillow",
        relevant=(SeenObject(category="bed", colour="white", position=(6.0, 6.0), probability=0.9, instance_id=3),),
        possible_targets=(
            SeenObject(category="pillow", colour="red", position=(6.0, 6.0), probability=0.9, instance_id=4),
        ),
        position=(6.0, 6.0),
        text="...",
        filter="conformal",
    )
    b.receive([msg], 1.0)
    com = b.explorer.values.question("q0").com.values()
    spec = b.explorer.spec
    i, j = spec.index_xy(6.0, 6.0)
    assert com[i, j] == pytest.approx(math.log(1.0 + 10.0))
    fi, fj = spec.index_xy(2.0, 2.0)
    assert com[fi, fj] <= 0.0  # far away: untouched
    final = b.explorer.values.final(["q0"])
    assert np.unravel_index(np.argmax(final), final.shape) == pytest.approx((i, j), abs=1)


def test_messages_for_others_or_without_communication_are_ignored() -> None:
    b = brain("mmeuc")
    msg = CalibratedMessage(
        run="t",
        sender="r1",
        seq=0,
        sim_time=1.0,
        recipient="r0",
        qid="q0",
        target="pillow",
        relevant=(),
        possible_targets=(
            SeenObject(category="pillow", colour="red", position=(6.0, 6.0), probability=0.9, instance_id=4),
        ),
        position=(6.0, 6.0),
        text="...",
        filter="conformal",
    )
    b.receive([msg], 1.0)
    assert b.received_messages == 0


def answer(confidence: float) -> SharedAnswer:
    return SharedAnswer(
        run="t",
        sender="r1",
        seq=3,
        sim_time=5.0,
        owner="r0",
        qid="q0",
        letter="C",
        confidence=confidence,
        probabilities=(),
        relevance=0.0,
    )


def test_a_partners_confident_answer_closes_the_owners_question() -> None:
    b = brain()
    b.receive([answer(0.95)], 5.0)
    assert b.book.accepted["q0"].letter == "C" and b.book.accepted["q0"].by == "r1"
    assert not b.book.own_open()
    (record,) = b.book.commit()
    assert record.qid == "q0" and record.answered_by == "r1" and not record.forced


def test_an_unconfident_or_unshared_answer_is_not_accepted() -> None:
    b = brain()
    b.receive([answer(0.6)], 5.0)
    assert "q0" not in b.book.accepted
    nb = brain("no-answer-sharing")
    nb.receive([answer(0.99)], 5.0)
    assert "q0" not in nb.book.accepted


def test_requests_open_and_withdraw_partner_questions() -> None:
    b = brain()
    req = Request(run="t", sender="r1", seq=0, sim_time=0.0, qid="q1", question="?", target_categories=("tv",))
    b.receive([req], 0.0)
    assert [q.qid for q in b.book.partner_open()] == ["q1"]
    b.receive(
        [
            Request(
                run="t",
                sender="r1",
                seq=1,
                sim_time=1.0,
                qid="q1",
                question="?",
                target_categories=("tv",),
                withdrawn=True,
            )
        ],
        1.0,
    )
    assert b.book.partner_open() == []
    # A robot cannot open a request for a question it does not own.
    foreign = Request(run="t", sender="r1", seq=2, sim_time=1.0, qid="q0", question="?", target_categories=("x",))
    b.receive([foreign], 1.0)
    assert b.book.partner_open() == []
