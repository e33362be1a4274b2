from __future__ import annotations

import asyncio
import math
from typing import Any, cast

import numpy as np
import pytest

from agents.agent import AgentBrain
from agents.communication import (
    Draws,
    Judgment,
    PartnerRequest,
    RelevanceJudge,
    Selection,
    conformal_option,
    message_value,
    sampled_option,
    select_objects,
    temper,
)
from agents.conformal import Thresholds
from agents.methods import METHODS
from agents.prompts import message_text
from agents.seeds import Streams
from commcp_runtime.config import AgentConfig
from commcp_runtime.schema import CalibratedMessage, ObjectInfo, Request, SeenObject, SharedAnswer
from tests.fakes.models import choice_result, generate_result

from .helpers import episode

TH = Thresholds(a=0.6, b=0.8, eps1_a=0.4, eps1_b=0.18, n_a=50, n_b=50, model="m", backend="b")


def draws(seed: int = 0, qid: str = "q0", step: int = 0) -> Draws:
    return Draws(Streams("tiny", seed, "r0"), qid, step)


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
        streams=Streams("tiny", 0, "r0"),
        use_tsdf=False,
    )


def test_template_is_filled_as_specified() -> None:
    text = message_text(["white bed", "red cushion"], "pillow", ["red pillow"], (3.24, 1.46))
    assert text == (
        "I see white bed, red cushion that may be relevant to your target pillow, and red pillow "
        "may be your target at (3.2, 1.5)."
    )


def test_the_message_names_each_object_once() -> None:
    text = message_text(["fridge", "plate", "fridge"], "table lamp", ["plate", "plate", "lamp"], (1.0, 2.0))
    assert text.startswith("I see fridge, plate that may be relevant to your target table lamp, and plate, lamp may")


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
    sel = select_objects(judged, "conformal", TH, draws())
    assert [o.instance_id for o in sel.targets] == [1] and [o.instance_id for o in sel.relevant] == [2]
    raw = select_objects(judged, "none", TH, draws())
    assert [o.instance_id for o in raw.targets] == [1]  # no-cp samples the LLM's letter: A at p = 0.9 / 0.9
    assert [o.instance_id for o in raw.relevant][:1] == [2]  # B is the bed's only letter with mass
    assert {o.instance_id for o in raw.relevant} <= {2, 3}  # the sink: B or C at 0.5 each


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
        cp = select_objects(judged, "conformal", TH, draws())
        control = select_objects(judged, "random", TH, draws(int(rng.integers(1000))))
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
        sel = select_objects(judged, "random", TH, draws(seed))
        assert counts(sel) == (1, 1)
        (target,), (relevant,) = sel.targets, sel.relevant
        picks.add((target.instance_id, relevant.instance_id))
    assert len(picks) > 1


def test_com_control_sends_nothing_when_the_filter_keeps_nothing() -> None:
    judged = [(obj(i, "thing"), Judgment({"C": 0.9, "B": 0.1})) for i in range(1, 5)]
    assert counts(select_objects(judged, "random", TH, draws())) == (0, 0)


def test_com_control_draws_by_request_and_step_not_by_method() -> None:
    judged = random_judged(np.random.default_rng(7))
    once = select_objects(judged, "random", TH, draws(1, "q0", 5))
    assert select_objects(judged, "random", TH, draws(1, "q0", 5)) == once  # the same stream every time


def test_tempered_probabilities_follow_the_formula() -> None:
    p = {"A": 0.5, "B": 0.3, "C": 0.15, "D": 0.05}
    t = 0.7
    total = sum(v ** (1 / t) for v in p.values())
    tempered = temper(p, t)
    assert tempered == pytest.approx({o: v ** (1 / t) / total for o, v in p.items()})
    assert sum(tempered.values()) == pytest.approx(1.0)
    assert tempered["A"] > p["A"] and tempered["D"] < p["D"]  # T < 1 sharpens
    assert temper(p, 1.0) == p
    logits = np.log(np.array(list(p.values())))  # the softmax of logits / T, as a model at T would report
    softmax = np.exp(logits / t) / np.exp(logits / t).sum()
    assert list(tempered.values()) == pytest.approx(list(softmax))
    with pytest.raises(ValueError):
        temper(p, 0.0)


def test_the_judge_tempers_the_workers_probabilities() -> None:
    class Worker:
        async def generate(self, *args: object, **kwargs: object) -> object:
            raise AssertionError("skip_analysis: no analysis asked")

        async def choice(self, *args: object, **kwargs: object) -> object:
            return choice_result({"A": 0.6, "B": 0.4, "C": 0.0, "D": 0.0})

    judge = RelevanceJudge(cast(Any, Worker()), 0, skip_analysis=True, temperature=0.5)
    req = PartnerRequest("r1", "q1", "where is the pillow?", ("pillow",))
    j = asyncio.run(judge.judge(obj(1, "pillow"), req, 0.0))
    assert j.p("A") == pytest.approx(0.36 / 0.52) and j.p("B") == pytest.approx(0.16 / 0.52)
    assert RelevanceJudge.for_agent(cast(Any, Worker()), 0, AgentConfig(llm_temperature=0.3)).temperature == 0.3


def test_the_choice_says_whether_it_reads_a_sampled_analysis() -> None:
    seen: list[object] = []

    class Worker:
        async def generate(self, *args: object, **kwargs: object) -> object:
            return generate_result("an analysis")

        async def choice(self, *args: object, **kwargs: object) -> object:
            seen.append(cast(dict[str, Any], kwargs["context"])["analysis"])
            return choice_result({"A": 0.6, "B": 0.4, "C": 0.0, "D": 0.0})

    req = PartnerRequest("r1", "q1", "where is the pillow?", ("pillow",))
    for skip in (False, True):
        asyncio.run(RelevanceJudge(cast(Any, Worker()), 0, skip_analysis=skip).judge(obj(1, "pillow"), req, 0.0))
    assert seen == [True, False]


def no_cp_choices(seed: int, judged: list[tuple[ObjectInfo, Judgment]]) -> tuple[tuple[int, ...], tuple[int, ...]]:
    sel = select_objects(judged, "none", None, draws(seed))
    return tuple(o.instance_id for o in sel.targets), tuple(o.instance_id for o in sel.relevant)


def test_no_cp_samples_its_choice_by_seed_and_commcp_does_not() -> None:
    """The same probabilities: No-CP's kept objects vary with the seed (a sampled letter per
    robot, object and question), CommCP's conformal filter does not."""
    judged = [(obj(i, "thing"), Judgment({"A": 0.3, "B": 0.3, "C": 0.3, "D": 0.1})) for i in range(1, 9)]
    assert len({no_cp_choices(seed, judged) for seed in range(6)}) > 1
    assert len({no_cp_choices(2, judged) for _ in range(3)}) == 1  # deterministic given the seed
    conformal = {
        tuple(o.instance_id for o in select_objects(judged, "conformal", TH, draws(seed)).relevant) for seed in range(6)
    }
    assert len(conformal) == 1


def test_no_cp_draw_is_per_object_and_question() -> None:
    j = Judgment({"A": 0.25, "B": 0.25, "C": 0.25, "D": 0.25})
    streams = Streams("tiny", 0, "r0")
    letters = {sampled_option(j, streams.rng("no-cp", i, "q0")) for i in range(40)}
    assert letters == set("ABCD")
    per_question = {sampled_option(j, Draws(streams, q, 0).no_cp(obj(1, "x"))) for q in ("q0", "q1", "q2", "q3", "q4")}
    assert len(per_question) > 1
    # the step does not enter a No-CP draw: the same object and question give one letter
    assert len({sampled_option(j, Draws(streams, "q0", k).no_cp(obj(1, "x"))) for k in range(5)}) == 1


def test_sampled_option_follows_the_probabilities() -> None:
    j = Judgment({"A": 0.7, "B": 0.2, "C": 0.1, "D": 0.0})
    streams = Streams("tiny", 0, "r0")
    drawn = [sampled_option(j, streams.rng("check", i)) for i in range(2000)]
    assert drawn.count("D") == 0
    assert abs(drawn.count("A") / 2000 - 0.7) < 0.04 and abs(drawn.count("C") / 2000 - 0.1) < 0.03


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
