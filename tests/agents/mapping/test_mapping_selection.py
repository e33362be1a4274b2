"""Weighted frontier selection."""

from __future__ import annotations

import math

import numpy as np
import pytest

from agents.mapping.frontiers import Frontier
from agents.mapping.selection import (
    MapView,
    SelectionParams,
    frontier_probabilities,
    log_weights,
    select_frontier,
)
from agents.mapping.values import ValueMaps
from commcp_runtime.errors import CommCPError
from commcp_runtime.grid import GridSpec

SPEC = GridSpec.from_bounds(0.0, 0.0, 10.0, 10.0)
ROBOT = (5.0, 5.0)
# Two frontiers at the same distance from the robot, facing away from it, east and west.
EAST = Frontier(SPEC.index_xy(7.05, 5.05), (7.05, 5.05), (1.0, 0.0), 6, (5.55, 5.05))
WEST = Frontier(SPEC.index_xy(2.95, 5.05), (2.95, 5.05), (-1.0, 0.0), 6, (4.45, 5.05))


def symmetric_view(values: np.ndarray | None) -> MapView:
    """Everything beyond x = 7 and below x = 3 is unexplored; nothing is occupied."""
    xs = SPEC.centres_xy(np.argwhere(np.ones(SPEC.shape_xy, dtype=bool)))[:, 0]
    unexplored = ((xs > 7.0) | (xs < 3.0)).reshape(SPEC.shape_xy)
    return MapView(SPEC, unexplored, SPEC.zeros_xy(np.bool_), values)


def east_valued_view() -> MapView:
    maps = ValueMaps(SPEC)
    maps.write_own("q", (8.0, 5.0), 0.8)
    maps.write_own("q", (2.0, 5.0), 0.1)
    return symmetric_view(maps.final(["q"]))


def share_of_east(view: MapView, step: int, seed: int = 7, n: int = 400) -> float:
    rng = np.random.default_rng(seed)
    picks = [select_frontier(view, [EAST, WEST], ROBOT, 0.0, step, rng) for _ in range(n)]
    return sum(c is not None and c.frontier is EAST for c in picks) / n


def test_value_terms_make_the_high_value_frontier_clearly_preferred() -> None:
    view = east_valued_view()
    p_east = frontier_probabilities(view, [EAST, WEST], ROBOT, step=5)[0]
    assert p_east > 0.7
    # 400 seeded draws follow those probabilities (binomial sd ≈ 0.02).
    assert share_of_east(view, step=5) == pytest.approx(p_east, abs=0.07)


def test_value_terms_are_skipped_in_the_first_steps() -> None:
    probs = frontier_probabilities(east_valued_view(), [EAST, WEST], ROBOT, step=1)
    np.testing.assert_allclose(probs, [0.5, 0.5], atol=1e-9)  # the scene is symmetric


def test_all_zero_values_give_a_uniform_choice() -> None:
    view = symmetric_view(SPEC.zeros_xy(np.float64))
    near = Frontier(SPEC.index_xy(5.55, 5.05), (5.55, 5.05), (1.0, 0.0), 2, (5.05, 5.05))
    probs = frontier_probabilities(view, [EAST, near], ROBOT, step=5)
    np.testing.assert_allclose(probs, [0.5, 0.5])
    assert 0.4 < share_of_east(symmetric_view(None), step=5) < 0.6


def test_distance_and_unexplored_rate_count_without_values() -> None:
    view = symmetric_view(None)
    far = Frontier(SPEC.index_xy(9.05, 9.05), (9.05, 9.05), (0.0, 1.0), 2, (9.05, 8.05))
    probs = frontier_probabilities(view, [EAST, far], ROBOT, step=0)
    assert probs[0] > probs[1]


def test_no_frontier_returns_none() -> None:
    rng = np.random.default_rng(0)
    assert select_frontier(east_valued_view(), [], ROBOT, 0.0, 5, rng) is None


def test_choice_is_seeded_and_faces_the_frontier() -> None:
    view = east_valued_view()
    a = select_frontier(view, [EAST, WEST], ROBOT, 0.0, 5, np.random.default_rng(3))
    b = select_frontier(view, [EAST, WEST], ROBOT, 0.0, 5, np.random.default_rng(3))
    assert a is not None and b is not None and a.index == b.index
    assert a.viewpoint == a.frontier.viewpoint
    expected = math.atan2(a.frontier.xy[1] - a.viewpoint[1], a.frontier.xy[0] - a.viewpoint[0])
    assert a.heading == pytest.approx(expected)
    assert a.probabilities.sum() == pytest.approx(1.0)


# --- the "best" rule (plain FBE: deterministic) ---------------------------------------------

FAR = Frontier(SPEC.index_xy(9.05, 9.05), (9.05, 9.05), (0.0, 1.0), 2, (9.05, 8.05))


def test_best_rule_is_the_same_for_every_seed_and_draws_nothing() -> None:
    view = east_valued_view()
    picks = set()
    for seed in range(10):
        rng = np.random.default_rng(seed)
        before = rng.bit_generator.state
        c = select_frontier(view, [FAR, EAST, WEST], ROBOT, 0.0, 5, rng, rule="best")
        assert c is not None and rng.bit_generator.state == before  # no draw consumed
        picks.add(c.frontier)
        np.testing.assert_array_equal(c.probabilities, np.eye(3)[c.index])
    assert len(picks) == 1


def test_sample_rule_depends_on_the_seed() -> None:
    view = symmetric_view(None)
    picks = {
        select_frontier(view, [EAST, WEST], ROBOT, 0.0, 5, np.random.default_rng(s)).index  # type: ignore[union-attr]
        for s in range(10)
    }
    assert picks == {0, 1}


def test_best_rule_takes_the_largest_exploration_weight() -> None:
    view = symmetric_view(None)
    c = select_frontier(view, [FAR, EAST], ROBOT, 0.0, 0, np.random.default_rng(0), rule="best")
    assert c is not None and c.frontier is EAST  # nearer, and unexplored space behind it
    rng = np.random.default_rng(11)
    cells = rng.integers(5, SPEC.shape_xy[0] - 5, size=(12, 2))
    many = [
        Frontier((int(i), int(j)), SPEC.centres_xy(np.array([[i, j]]))[0].tolist(), (1.0, 0.0), 3, (5.0, 5.0))
        for i, j in cells
    ]
    dist = np.linalg.norm(np.array([f.xy for f in many]) - np.asarray(ROBOT), axis=1)
    expected = int(np.argmax(log_weights(view, many, dist, False, SelectionParams())))
    got = select_frontier(view, many, ROBOT, 0.0, 5, np.random.default_rng(0), rule="best")
    assert got is not None and got.index == expected


def test_best_rule_ignores_values_and_breaks_ties_by_position() -> None:
    # East and west tie on the exploration terms; the value map favours east, the rule does not look.
    view = east_valued_view()
    dist = np.linalg.norm(np.array([EAST.xy, WEST.xy]) - np.asarray(ROBOT), axis=1)
    tie = log_weights(view, [EAST, WEST], dist, False, SelectionParams())
    assert tie[0] == tie[1]
    for order in ([EAST, WEST], [WEST, EAST]):
        c = select_frontier(view, order, ROBOT, 0.0, 5, np.random.default_rng(0), rule="best")
        assert c is not None and c.frontier is WEST  # smaller x
    south = Frontier(SPEC.index_xy(5.05, 2.95), (5.05, 2.95), (0.0, -1.0), 4, (5.05, 3.45))
    north = Frontier(SPEC.index_xy(5.05, 7.05), (5.05, 7.05), (0.0, 1.0), 4, (5.05, 6.55))
    for order in ([north, south], [south, north]):
        c = select_frontier(
            view, order, ROBOT, 0.0, 5, np.random.default_rng(0), distances_m=np.array([2.0, 2.0]), rule="best"
        )
        assert c is not None and c.frontier is south  # same x: smaller y


def test_unknown_rule_is_refused() -> None:
    with pytest.raises(CommCPError, match="frontier rule"):
        select_frontier(east_valued_view(), [EAST], ROBOT, 0.0, 5, np.random.default_rng(0), rule="greedy")  # type: ignore[arg-type]
