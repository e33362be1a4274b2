"""The oracle backend: ground truth, content-seeded determinism, confidence that means something."""

from __future__ import annotations

import itertools
import json
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from commcp_runtime.errors import CommCPError
from commcp_runtime.household import relation
from inference_worker.backends.base import ChoiceItem, GenerateItem, create_backend
from inference_worker.backends.oracle import OracleBackend, answer_confuser
from inference_worker.backends.standin import PROFILES, StandInParams, expected_calibration_error, observe

LETTERS = ("A", "B", "C", "D")
SOFA = {"instance_id": 7, "category": "sofa", "colour": "red", "position": [2.0, 1.0, 0.4],
        "room": "living room", "state": "", "pixels": 900}  # fmt: skip
LAMP = {"instance_id": 8, "category": "lamp", "colour": "white", "position": [9.0, 9.0, 1.0],
        "room": "bedroom", "state": "on", "pixels": 300}  # fmt: skip


def colour_question(qid: str = "q0") -> dict[str, Any]:
    return {"qid": qid, "owner": "r0", "qtype": "identification",
            "text": f"What colour is the sofa ({qid})?", "choices": ["blue", "Red", "green", "black"],
            "target_categories": ["sofa"], "attribute": "colour", "room": ""}  # fmt: skip


# The run's answer key as the worker adds it: each room's objects (the kitchen's 9 is an oven).
KEY = {"scene_id": "s", "rooms": {"living room": [7, 20], "bedroom": [8, 21], "kitchen": [1, 2, 3, 9]}}


def ask(kind: str, visible: list[dict[str, Any]], seed: int = 0, options: tuple[str, ...] = LETTERS,
        question: dict[str, Any] | None = None, **extra: Any) -> ChoiceItem:  # fmt: skip
    context = {"kind": kind, "question": question or colour_question(), "visible": visible, "answer_key": KEY, **extra}
    return ChoiceItem(messages=(("user", "ignored"),), options=options, context=context, seed=seed)


@pytest.fixture
def oracle() -> OracleBackend:
    backend = create_backend("oracle")
    assert isinstance(backend, OracleBackend) and backend.is_oracle
    return backend


def test_same_evidence_same_belief_whatever_the_seed_step_or_robot(oracle: OracleBackend) -> None:
    """The query's seed (run seed, step) is ignored; the visible evidence decides."""
    first = oracle.choice_batch([ask("answer", [SOFA], seed=3)])[0]
    assert oracle.choice_batch([ask("answer", [LAMP], 1), ask("answer", [SOFA], seed=99)])[1] == first
    assert OracleBackend().choice_batch([ask("answer", [LAMP, SOFA], seed=12345)])[0] == first
    moved = {**SOFA, "position": [2.1, 1.0, 0.4]}  # another robot's sighting of the same object
    assert oracle.choice_batch([ask("answer", [moved], seed=7)])[0] == first
    closer = {**SOFA, "pixels": 40}  # different evidence quality: may differ
    assert oracle.choice_batch([ask("answer", [closer])])[0] != first


def questions(n: int) -> list[dict[str, Any]]:
    return [colour_question(f"q{i}") for i in range(n)]


def accuracy_and_confidence(oracle: OracleBackend, pixels: int, n: int = 400) -> tuple[float, float]:
    """Over ``n`` distinct questions: accuracy and mean top probability at one view quality."""
    obj = {**SOFA, "pixels": pixels}
    probs = np.array(oracle.choice_batch([ask("answer", [obj], question=q) for q in questions(n)]))
    np.testing.assert_allclose(probs.sum(axis=1), 1.0)
    return float(np.mean(probs.argmax(axis=1) == 1)), float(probs.max(axis=1).mean())


def test_accuracy_and_confidence_rise_with_view_quality(oracle: OracleBackend) -> None:
    levels = [accuracy_and_confidence(oracle, px) for px in (5, 20, 60, 150, 2000)]
    accuracies, confidences = zip(*levels, strict=True)
    assert all(b >= a - 0.02 for a, b in itertools.pairwise(accuracies))
    assert all(b > a for a, b in itertools.pairwise(confidences))
    assert accuracies[-1] > 0.85 and confidences[0] < 0.4


def test_confidence_is_monotone_in_quality_when_right(oracle: OracleBackend) -> None:
    for q in questions(50):
        reports = [
            oracle.choice_batch([ask("answer", [{**SOFA, "pixels": px}], question=q)])[0]
            for px in (30, 60, 120, 240, 480, 960)
        ]
        tops = [max(r) for r in reports if int(np.argmax(r)) == 1]
        assert all(b >= a - 1e-12 for a, b in itertools.pairwise(tops))


def reliability(oracle: OracleBackend, n: int = 1500) -> tuple[list[float], list[bool]]:
    """Confidence and correctness of answer reports over questions and qualities."""
    rng = np.random.default_rng(0)
    conf, hit = [], []
    for i, q in enumerate(questions(n)):
        obj = {**SOFA, "pixels": int(rng.integers(1, 400))}
        p = oracle.choice_batch([ask("answer", [obj], question={**q, "qid": f"r{i}"})])[0]
        conf.append(max(p))
        hit.append(int(np.argmax(p)) == 1)
    return conf, hit


def test_answers_are_calibrated_within_a_bound(oracle: OracleBackend) -> None:
    conf, hit = reliability(oracle)
    assert expected_calibration_error(conf, hit) < 0.06
    wrong = [c for c, h in zip(conf, hit, strict=True) if not h]
    right = [c for c, h in zip(conf, hit, strict=True) if h]
    assert np.mean(right) > np.mean(wrong) + 0.2  # confidence predicts correctness


def test_no_evidence_no_claim(oracle: OracleBackend) -> None:
    probs = oracle.choice_batch([ask("answer", [LAMP])])[0]
    assert probs == [0.25] * 4  # uniform: can never pass a confidence check
    faint = {**SOFA, "pixels": 0}
    assert oracle.truth(ask("answer", [faint]).context, LETTERS).index is None


def test_view_relevance_rises_with_quality(oracle: OracleBackend) -> None:
    def rel(visible: list[dict[str, Any]]) -> float:
        return oracle.choice_batch([ask("view_relevance", visible, options=("Yes", "No"))])[0][0]

    assert rel([SOFA]) > 0.9 > rel([{**SOFA, "pixels": 15}]) > rel([{**SOFA, "pixels": 5}]) > rel([LAMP])
    assert rel([LAMP]) < 0.01


def test_systematic_confusions() -> None:
    colour = colour_question()
    assert answer_confuser({**colour, "choices": ["blue", "red", "orange", "grey"]}, 1, "red") == 2
    count = {"qid": "c", "qtype": "counting", "choices": ["1", "2", "3", "4"]}
    assert answer_confuser(count, 2, "3") == 1 and answer_confuser(count, 0, "1") == 1
    exists = {"qid": "e", "qtype": "existence", "choices": ["Yes", "No"]}
    assert answer_confuser(exists, 1, "no") == 0


def counting_question() -> dict[str, Any]:
    return {"qid": "qc", "owner": "r0", "qtype": "counting", "text": "How many chairs are in the kitchen?",
            "choices": ["1", "2", "3", "4"], "target_categories": ["chair"], "attribute": "count",
            "room": "kitchen"}  # fmt: skip


def chair(i: int, pixels: int = 2000) -> dict[str, Any]:
    return {**SOFA, "instance_id": i, "category": "chair", "room": "kitchen", "pixels": pixels}


def test_counting_accumulates_detections_over_views(oracle: OracleBackend) -> None:
    q = counting_question()
    one_view = oracle.truth(ask("answer", [chair(1)], question=q).context, LETTERS)
    assert one_view.index == 0  # counts what it has detected: 1, with a weak signal
    remembered = ask("answer", [chair(3)], question=q, seen=[chair(1), chair(2)])
    truth = oracle.truth(remembered.context, LETTERS)
    assert truth.index == 2 and truth.strength > 2 * one_view.strength


def test_existence_no_needs_a_look_around_the_room(oracle: OracleBackend) -> None:
    """A "no" is as strong as the share of the room's objects detected (the answer key's
    kitchen holds 1, 2, 3 and an oven, 9); an object of another room says nothing."""
    q = {**counting_question(), "qtype": "existence", "choices": ["Yes", "No"], "target_categories": ["oven"]}
    partial = oracle.truth(ask("answer", [chair(1)], options=("A", "B"), question=q).context, ("A", "B"))
    full = oracle.truth(ask("answer", [chair(1)], options=("A", "B"), question=q,
                            seen=[chair(2), chair(3)]).context, ("A", "B"))  # fmt: skip
    assert partial.index == full.index == 1 and full.strength == pytest.approx(3 * partial.strength)
    oven = {**chair(9), "category": "oven"}
    assert oracle.truth(ask("answer", [oven], options=("A", "B"), question=q).context, ("A", "B")).index == 0
    elsewhere = {**chair(4), "room": "bedroom"}
    assert oracle.truth(ask("answer", [elsewhere], options=("A", "B"), question=q).context,
                        ("A", "B")).index is None  # fmt: skip


def test_an_answer_query_needs_the_answer_key(oracle: OracleBackend) -> None:
    item = ask("answer", [chair(1)], question=counting_question())
    del item.context["answer_key"]
    with pytest.raises(CommCPError, match="answer key"):
        oracle.choice_batch([item])


def room_question(qid: str) -> dict[str, Any]:
    return {**colour_question(qid), "text": f"What colour is the sofa in the living room ({qid})?"}


def test_a_distractor_in_view_can_make_the_stand_in_answer_wrong() -> None:
    """Only a blue sofa of the bedroom is in view; the question is about the living room's
    red one. The stand-in takes it for the subject, as a VLM would: a wrong answer, often
    confident enough to pass the agents' acceptance rule (Ans x Rel > 0.9)."""
    distractor = {**SOFA, "instance_id": 20, "colour": "blue", "room": "bedroom", "pixels": 2000}
    for recognition, min_accepted in ((0.0, 0.5), (StandInParams().room_recognition, 0.3)):
        oracle = OracleBackend(params=StandInParams(room_recognition=recognition))
        answers = [oracle.choice_batch([ask("answer", [distractor], question=room_question(f"d{i}"))])[0]
                   for i in range(200)]  # fmt: skip
        relevance = [oracle.choice_batch([ask("view_relevance", [distractor], options=("Yes", "No"),
                                              question=room_question(f"d{i}"))])[0][0] for i in range(200)]  # fmt: skip
        wrong = [int(np.argmax(a)) == 0 and max(a) > 0.5 for a in answers]  # a claim of "blue", the distractor's
        accepted_wrong = [w and max(a) * r > 0.9 for w, a, r in zip(wrong, answers, relevance, strict=True)]
        assert np.mean(wrong) > 0.8
        assert np.mean(accepted_wrong) > min_accepted
    both = OracleBackend().truth(ask("answer", [distractor, SOFA], question=room_question("b")).context, LETTERS)
    assert both.index == 1  # with the living room's sofa in view too, the named room wins


def test_a_colour_the_wording_names_rules_out_other_colours(oracle: OracleBackend) -> None:
    q = {**colour_question(), "qtype": "location", "text": "Where is the red sofa?",
         "choices": ["bedroom", "living room", "kitchen", "hall"]}  # fmt: skip
    blue = {**SOFA, "instance_id": 20, "colour": "blue", "room": "bedroom"}
    assert oracle.truth(ask("answer", [blue], question=q).context, LETTERS).index is None
    assert oracle.truth(ask("answer", [blue, SOFA], question=q).context, LETTERS).index == 1


def test_counting_confidence_follows_the_observed_share_of_the_room(oracle: OracleBackend) -> None:
    """The same two chairs detected, and half the room's objects seen: the same belief,
    whether one more chair is still unseen (room A) or none (room B). Seeing more of the
    room's other objects strengthens it."""
    q = counting_question()
    table = {**chair(10), "category": "table"}
    seen = [chair(1), chair(2)]
    room_a = {**KEY, "rooms": {"kitchen": [1, 2, 3, 10]}}  # chair 3 unseen
    room_b = {**KEY, "rooms": {"kitchen": [1, 2, 10, 11]}}  # every chair seen
    a = oracle.truth(ask("answer", [], question=q, seen=seen, answer_key=room_a).context, LETTERS)
    b = oracle.truth(ask("answer", [], question=q, seen=seen, answer_key=room_b).context, LETTERS)
    assert a.index == b.index == 1 and a.strength == pytest.approx(b.strength)
    more = oracle.truth(ask("answer", [table], question=q, seen=seen, answer_key=room_b).context, LETTERS)
    assert more.strength == pytest.approx(b.strength * 1.5**2)  # coverage 3/4 against 2/4, squared


def test_other_kinds_follow_ground_truth(oracle: OracleBackend) -> None:
    worth = ask("explore_worth", [SOFA], 0, ("Yes", "No"))
    assert oracle.truth(worth.context, ("Yes", "No")).index == 0
    points = [{"letter": "A", "x": 9.0, "y": 8.0}, {"letter": "B", "x": 2.5, "y": 1.5}]
    direction = ask("direction", [SOFA, LAMP], 0, ("A", "B"), points=points)
    assert oracle.truth(direction.context, ("A", "B")).index == 1
    assert oracle.truth(ask("direction", [], 0, ("A", "B"), points=points).context,
                        ("A", "B")).index is None  # fmt: skip


def relevance_context(observed: str, target: str = "sofa", iid: int = 7) -> dict[str, Any]:
    return {
        "kind": "object_relevance",
        "observed": {**SOFA, "category": observed, "instance_id": iid},
        "request": {"qid": "q0", "target_categories": [target]},
    }


@pytest.mark.parametrize("observed", ["sofa", "pillow", "toilet", "wall", "couch"])
def test_object_relevance_follows_household_relation(oracle: OracleBackend, observed: str) -> None:
    context = relevance_context(observed)
    truth = oracle.truth(context, LETTERS)
    assert truth.index is not None and LETTERS[truth.index] == relation(observed, "sofa")
    (text,) = oracle.generate_batch([GenerateItem((("user", "x"),), context=context)])
    assert text.startswith("[oracle]") and observed in text


def test_object_relevance_is_one_judgment_per_category_pair(oracle: OracleBackend) -> None:
    first = oracle.choice_batch([ChoiceItem((("user", "x"),), LETTERS, context=relevance_context("pillow"))])
    other = oracle.choice_batch([ChoiceItem((("user", "y"),), LETTERS, seed=5,
                                            context=relevance_context("pillow", iid=99))])  # fmt: skip
    assert first == other


def test_a_sampled_analysis_moves_part_of_the_judgment(oracle: OracleBackend) -> None:
    """With an analysis sampled under the query's seed, the same category pair gets a
    different judgment per seed, the seed's share of the noise is the profile's, and the
    same seed gives the same judgment."""
    sampled = {**relevance_context("pillow"), "analysis": True}

    def probs(seed: int, context: dict[str, Any] = sampled) -> list[float]:
        return oracle.choice_batch([ChoiceItem((("user", "x"),), LETTERS, seed=seed, context=context)])[0]

    assert probs(1) == probs(1) and probs(1) != probs(2)
    assert probs(1, relevance_context("pillow")) == probs(2, relevance_context("pillow"))
    truth = oracle.truth(sampled, LETTERS)
    assert truth.sample_share == oracle.params.llm_analysis_share == 0.5
    # The noise stays standard normal: share 0.5 mixes the content's draw and the seed's.
    z = [np.log(probs(s)) for s in range(400)]
    spread = np.std([v - v.mean() for v in z], axis=0)
    fixed = OracleBackend("oracle", params=replace(oracle.params, llm_analysis_share=1.0))
    full = [np.log(fixed.choice_batch([ChoiceItem((("user", "x"),), LETTERS, seed=s, context=sampled)])[0])
            for s in range(400)]  # fmt: skip
    assert 0.5 < float(np.mean(spread / np.std([v - v.mean() for v in full], axis=0))) < 1.0


def test_llm_over_assigns_relevance_to_unrelated_objects() -> None:
    """With its bias, the simulated LLM calls an unrelated (C) object relevant (B) more
    often than the reverse, and those mistakes come with lower confidence."""
    p = PROFILES["oracle"]
    c_as_b, b_as_c = 0, 0
    wrong_conf: list[float] = []
    right_conf: list[float] = []
    for seed in range(3000):
        probs = observe(4, 2, p.llm_signal, seed, 1, p.llm_relevance_bias)
        c_as_b += int(np.argmax(probs)) == 1
        (right_conf if int(np.argmax(probs)) == 2 else wrong_conf).append(max(probs))
        b_as_c += int(np.argmax(observe(4, 1, p.llm_signal, seed + 10**6))) == 2
    assert c_as_b > 2 * b_as_c
    assert np.mean(right_conf) > np.mean(wrong_conf) + 0.1


def test_profiles_and_parameter_files(tmp_path: Path) -> None:
    assert OracleBackend("oracle-llm-weak").params.llm_signal < OracleBackend("oracle").params.llm_signal
    with pytest.raises(CommCPError, match="unknown oracle profile"):
        OracleBackend("oracle-nonsense")
    path = tmp_path / "params.json"
    path.write_text(json.dumps({"llm_signal": 1.0}))
    assert OracleBackend("oracle", path=str(path)).params.llm_signal == 1.0
    path.write_text(json.dumps({"llm_sigal": 1.0}))
    with pytest.raises(CommCPError, match="unknown keys"):
        OracleBackend("oracle", path=str(path))
    with pytest.raises(CommCPError, match="must be > 0"):
        StandInParams(vlm_signal=0.0)


def test_bad_context_is_a_clear_error(oracle: OracleBackend) -> None:
    with pytest.raises(CommCPError, match="'kind'"):
        oracle.choice_batch([ChoiceItem((("user", "x"),), LETTERS, context={})])
    with pytest.raises(CommCPError, match="3 options for 4 choices"):
        oracle.choice_batch([ask("answer", [SOFA], 0, ("A", "B", "C"))])
