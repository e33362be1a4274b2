"""Benchmark questions: schema, balance, determinism and an independent answer check."""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest

from commcp_runtime.schema.messages import QUESTION_TYPES
from sim_host.benchmark.phrases import article, plural, room_phrase, there_is
from sim_host.benchmark.questions import Question, generate_questions
from sim_host.benchmark.questions_check import CheckFailure, check_question
from sim_host.world import Scene, generate_scene

Generated = list[tuple[Scene, list[Question]]]

SIZES = ("small", "medium", "large")


@pytest.fixture(scope="module")
def generated() -> Generated:
    out: Generated = []
    for i in range(10):
        scene = generate_scene(100 + i, SIZES[i % 3])
        out.append((scene, generate_questions(scene, np.random.default_rng(i))))
    return out


def test_independent_check_agrees(generated: Generated) -> None:
    for scene, questions in generated:
        for spec, letter in questions:
            check_question(scene, spec, letter)


def test_checker_catches_wrong_letters(generated: Generated) -> None:
    scene, questions = generated[0]
    for spec, letter in questions:
        wrong = next(x for x in spec.letters if x != letter)
        with pytest.raises(CheckFailure):
            check_question(scene, spec, wrong)


def test_balance_owners_and_prefixes(generated: Generated) -> None:
    totals: Counter[str] = Counter()
    for _, questions in generated:
        assert len(questions) >= 12
        types = [spec.qtype for spec, _ in questions]
        totals.update(types)
        assert len(set(types[:3])) == 3 and set(types[:6]) == set(QUESTION_TYPES)
        for i, (spec, _) in enumerate(questions):
            assert spec.owner == f"r{i // 3}"
        robots = [types[3 * k : 3 * k + 3] for k in range(4)]
        assert all(len(set(r)) == 3 for r in robots)
        assert len({spec.text for spec, _ in questions}) == len(questions)
    assert min(totals.values()) >= 20


def test_choice_shapes(generated: Generated) -> None:
    letters: Counter[str] = Counter()
    for scene, questions in generated:
        rooms = {r.name for r in scene.rooms}
        for spec, letter in questions:
            letters[letter] += 1
            n = 2 if spec.qtype in ("existence", "state") else 4
            assert len(spec.choices) == n and letter in spec.letters
            if spec.qtype == "location":
                assert set(spec.choices) <= rooms
            if spec.qtype == "counting":
                assert [int(c) for c in spec.choices] == list(range(int(spec.choices[0]), int(spec.choices[0]) + 4))
            if spec.qtype == "state":
                assert spec.choices in (("on", "off"), ("open", "closed"))
            if spec.qtype in ("counting", "existence"):
                assert spec.room in rooms
            else:
                assert spec.room == ""
    assert {"A", "B", "C", "D"} <= set(letters)


def test_existence_is_balanced(generated: Generated) -> None:
    answers = Counter(letter for _, qs in generated for s, letter in qs if s.qtype == "existence")
    assert answers["A"] > 0 and answers["B"] > 0
    assert abs(answers["A"] - answers["B"]) <= max(answers.values()) // 2 + 1


def test_deterministic() -> None:
    scene = generate_scene(7, "medium")
    a = generate_questions(scene, np.random.default_rng(3))
    b = generate_questions(scene, np.random.default_rng(3))
    assert a == b


def test_fewer_questions_are_a_prefix_of_more(generated: Generated) -> None:
    """The sim asks exactly robots x per robot questions: the same first ones as the default 12."""
    for i, (scene, questions) in enumerate(generated):
        for count in (1, 2, 3, 6, 9):
            assert generate_questions(scene, np.random.default_rng(i), count) == questions[:count]


def test_phrases() -> None:
    assert plural("dining chair") == "dining chairs"
    assert plural("knife") == "knives"
    assert plural("toothbrush") == "toothbrushes"
    assert plural("shoes") == "shoes"
    assert room_phrase("bedroom 2") == "bedroom 2"
    assert room_phrase("kitchen") == "the kitchen"


def test_articles_fit_plural_only_and_mass_nouns() -> None:
    assert [article(w) for w in ("lamp", "oven", "clothes", "soap")] == ["a", "an", "any", "any"]
    assert there_is("clothes") == "Are there any clothes"
    assert there_is("toilet paper") == "Is there any toilet paper"
    assert there_is("apple") == "Is there an apple"


def test_no_question_asks_for_a_plural_only_or_mass_noun_with_a(generated: Generated) -> None:
    texts = [spec.text for _, questions in generated for spec, _ in questions]
    nouns = ("clothes", "shoes", "keys", "soap", "detergent", "toilet paper")
    assert not [t for t in texts if any(f" a {w} " in t for w in nouns)]
    assert [t for t in texts if t.startswith(("Are there any", "Is there any"))]  # and the checker reads them
