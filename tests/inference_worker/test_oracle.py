"""The oracle backend: ground truth, determinism, noise and overconfidence."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from commcp_runtime.errors import CommCPError
from commcp_runtime.household import relation
from inference_worker.backends.base import ChoiceItem, GenerateItem, create_backend
from inference_worker.backends.oracle import OracleBackend

LETTERS = ("A", "B", "C", "D")
SOFA = {"instance_id": 7, "category": "sofa", "colour": "red", "position": [2.0, 1.0, 0.4],
        "room": "living room", "state": "", "pixels": 900}  # fmt: skip
LAMP = {"instance_id": 8, "category": "lamp", "colour": "white", "position": [9.0, 9.0, 1.0],
        "room": "bedroom", "state": "on", "pixels": 300}  # fmt: skip


def colour_question() -> dict[str, Any]:
    return {"qid": "q0", "owner": "r0", "qtype": "identification",
            "text": "What colour is the sofa?", "choices": ["blue", "Red", "green", "black"],
            "target_categories": ["sofa"], "evidence_ids": [7], "attribute": "colour",
            "room": ""}  # fmt: skip


def ask(kind: str, visible: list[dict[str, Any]], seed: int, options: tuple[str, ...] = LETTERS,
        **extra: Any) -> ChoiceItem:  # fmt: skip
    context = {"kind": kind, "question": colour_question(), "visible": visible, **extra}
    return ChoiceItem(messages=(("user", "ignored"),), options=options, context=context, seed=seed)


@pytest.fixture
def oracle() -> OracleBackend:
    backend = create_backend("oracle")
    assert isinstance(backend, OracleBackend) and backend.is_oracle
    return backend


def test_deterministic_for_equal_seed_and_context(oracle: OracleBackend) -> None:
    item = ask("answer", [SOFA], seed=3)
    first = oracle.choice_batch([item])[0]
    assert oracle.choice_batch([ask("answer", [LAMP], 1), item])[1] == first
    assert OracleBackend().choice_batch([item])[0] == first
    assert oracle.choice_batch([ask("answer", [SOFA], seed=4)])[0] != first


def sweep(oracle: OracleBackend, visible: list[dict[str, Any]]) -> tuple[float, float]:
    """(accuracy, mean reported top probability) of the colour question over 400 seeds."""
    probs = np.array(oracle.choice_batch([ask("answer", visible, s) for s in range(400)]))
    np.testing.assert_allclose(probs.sum(axis=1), 1.0)
    return float(np.mean(probs.argmax(axis=1) == 1)), float(probs.max(axis=1).mean())


def test_right_most_of_the_time_when_evidence_visible(oracle: OracleBackend) -> None:
    accuracy, confidence = sweep(oracle, [SOFA, LAMP])
    assert 0.85 <= accuracy <= 0.95
    assert confidence > accuracy  # overconfident even when informed


def test_overconfident_when_evidence_hidden(oracle: OracleBackend) -> None:
    accuracy, confidence = sweep(oracle, [LAMP])
    assert accuracy < 0.4
    assert confidence > accuracy + 0.25


def test_tiny_objects_are_not_seen(oracle: OracleBackend) -> None:
    faint = {**SOFA, "pixels": 0}
    assert oracle.truth(ask("answer", [faint], 0).context, LETTERS).index is None


def test_view_relevance_is_low_without_evidence(oracle: OracleBackend) -> None:
    def rel(visible: list[dict[str, Any]]) -> float:
        items = [ask("view_relevance", visible, s, ("Yes", "No")) for s in range(100)]
        return float(np.mean([p[0] for p in oracle.choice_batch(items)]))

    assert rel([SOFA]) > 0.8 > 0.2 > rel([LAMP])


def test_other_kinds_follow_ground_truth(oracle: OracleBackend) -> None:
    worth = ask("explore_worth", [SOFA], 0, ("Yes", "No"))
    assert oracle.truth(worth.context, ("Yes", "No")).index == 0
    points = [{"letter": "A", "x": 9.0, "y": 8.0}, {"letter": "B", "x": 2.5, "y": 1.5}]
    direction = ask("direction", [SOFA, LAMP], 0, ("A", "B"), points=points)
    assert oracle.truth(direction.context, ("A", "B")).index == 1
    assert oracle.truth(ask("direction", [], 0, ("A", "B"), points=points).context,
                        ("A", "B")).index is None  # fmt: skip


@pytest.mark.parametrize("observed", ["sofa", "pillow", "toilet", "wall", "couch"])
def test_object_relevance_follows_household_relation(oracle: OracleBackend, observed: str) -> None:
    context = {"kind": "object_relevance", "observed": {**SOFA, "category": observed},
               "request": {"qid": "q0", "target_categories": ["sofa"]}}  # fmt: skip
    truth = oracle.truth(context, LETTERS)
    assert truth.index is not None and LETTERS[truth.index] == relation(observed, "sofa")
    (text,) = oracle.generate_batch([GenerateItem((("user", "x"),), context=context)])
    assert text.startswith("[oracle]") and observed in text


def test_bad_context_is_a_clear_error(oracle: OracleBackend) -> None:
    with pytest.raises(CommCPError, match="'kind'"):
        oracle.choice_batch([ChoiceItem((("user", "x"),), LETTERS, context={})])
    with pytest.raises(CommCPError, match="3 options for 4 choices"):
        oracle.choice_batch([ask("answer", [SOFA], 0, ("A", "B", "C"))])
