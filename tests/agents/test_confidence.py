from __future__ import annotations

import pytest

from agents.confidence import QuestionTracker, confident_letter


def test_unique_letter_above_threshold_is_accepted() -> None:
    assert confident_letter({"A": 0.9, "B": 0.05, "C": 0.03, "D": 0.02}, 0.9, eps2=0.3) == "A"


def test_boundary_is_strict() -> None:
    # 0.75 * 1.0 = 0.75 = 1 - eps2 exactly (binary-exact values): not accepted (strict >)
    assert confident_letter({"A": 0.75, "B": 0.25}, 1.0, eps2=0.25) is None
    assert confident_letter({"A": 0.7501, "B": 0.2499}, 1.0, eps2=0.25) == "A"


def test_low_relevance_rejects_a_confident_answer() -> None:
    assert confident_letter({"A": 0.99, "B": 0.01}, 0.5, eps2=0.3) is None


def test_two_letters_passing_is_not_unique() -> None:
    # Only possible with a loose threshold: both 0.5 * 1.0 > 1 - 0.6
    assert confident_letter({"A": 0.5, "B": 0.5}, 1.0, eps2=0.6) is None


@pytest.mark.parametrize("rel", [0.0, 1.0])
def test_no_letter_passing(rel: float) -> None:
    assert confident_letter({"A": 0.25, "B": 0.25, "C": 0.25, "D": 0.25}, rel, eps2=0.3) is None


def test_tracker_keeps_the_best_weighted_letter() -> None:
    tr = QuestionTracker()
    tr.update({"A": 0.6, "B": 0.4}, 0.5, 1.0)  # 0.30
    tr.update({"A": 0.2, "B": 0.8}, 0.9, 2.0)  # 0.72
    tr.update({"A": 0.9, "B": 0.1}, 0.3, 3.0)  # 0.27
    assert tr.best_letter == "B" and tr.best_score == pytest.approx(0.72)
