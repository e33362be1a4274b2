"""Choosing the next frontier (EUC's weighted sampling, REFERENCE §2).

weight = exp(unexplored_rate / 0.2) · exp(unoccupied_rate / 2.0)
         · exp(value_at_point / 0.5) · exp(mean_value_along_normal / 0.5) · exp(−distance / 10)

The rates and the mean value are sampled from the frontier point along its normal, one
sample per cell, over 3 m (unexplored), 1 m (unoccupied) and 3 m (value); samples that
leave the grid are not counted. Weights are combined in log space so that large values
cannot overflow.

Which rule applies at a step:

* before ``value_free_steps`` steps: the value terms are skipped (EUC does the same while
  its value map is still empty of meaning);
* afterwards, if every frontier's value inputs are 0 (no value map, as for plain frontier
  exploration, or nothing written yet near any frontier): a uniformly random frontier;
* otherwise: all five terms.

That is the ``"sample"`` rule. The ``"best"`` rule (plain frontier-based exploration, the
paper's MMFBE, a deterministic rule-based method) never samples: it takes the frontier of
the largest exploration weight without value terms (unexplored rate, unoccupied rate and
distance), ties going to the smallest x, then the smallest y, and draws nothing from the
generator.

Every random draw comes from the caller's ``np.random.Generator``. Approaching goals more
than 3 m away in 3 m steps is the simulator's job; this returns the goal only.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, get_args

import numpy as np

from commcp_runtime.errors import CommCPError
from commcp_runtime.grid import BoolArray, FloatArray, GridSpec
from tests.agents.mapping.reference.frontiers import Frontier, heading_to

FrontierRule = Literal["sample", "best"]
FRONTIER_RULES: tuple[FrontierRule, ...] = get_args(FrontierRule)


def check_rule(rule: str) -> FrontierRule:
    """``rule`` as a :data:`FrontierRule`, or a :class:`CommCPError` naming the known ones."""
    for known in FRONTIER_RULES:
        if rule == known:
            return known
    raise CommCPError(f"unknown frontier rule {rule!r}; one of {', '.join(FRONTIER_RULES)}")


@dataclass(frozen=True)
class SelectionParams:
    unexplored_len_m: float = 3.0
    unexplored_temp: float = 0.2
    unoccupied_len_m: float = 1.0
    unoccupied_temp: float = 2.0
    value_len_m: float = 3.0
    point_value_temp: float = 0.5
    normal_value_temp: float = 0.5
    distance_scale_m: float = 10.0
    value_free_steps: int = 2


@dataclass(frozen=True)
class Choice:
    """The chosen frontier, where to stand and which way to face, and the probability with
    which each frontier was chosen (for logs and visualisation; one-hot for the "best" rule)."""

    index: int
    frontier: Frontier
    viewpoint: tuple[float, float]
    heading: float
    probabilities: FloatArray


@dataclass(frozen=True)
class MapView:
    """The grids selection reads (one step's snapshot)."""

    spec: GridSpec
    unexplored: BoolArray
    occupied: BoolArray
    values: FloatArray | None = None


def sample_along(spec: GridSpec, grid: np.ndarray, frontiers: list[Frontier], length_m: float) -> FloatArray:
    """Per frontier, the mean of ``grid`` at one-cell steps from its point along its normal
    (the point itself excluded), over the samples inside the grid (0 when none is)."""
    steps = np.arange(1, spec.whole_cells(length_m) + 1, dtype=np.float64) * spec.cell
    pts = np.array([f.xy for f in frontiers])[:, None, :]
    normals = np.array([f.normal for f in frontiers])[:, None, :]
    cells = spec.cells_xy(pts + normals * steps[None, :, None])  # F x n x 2
    inside = spec.in_bounds_xy(cells)
    safe = np.where(inside[..., None], cells, 0)
    vals = np.where(inside, grid[safe[..., 0], safe[..., 1]], 0.0).astype(np.float64)
    return np.asarray(vals.sum(axis=1) / np.maximum(inside.sum(axis=1), 1))


def exploration_terms(view: MapView, frontiers: list[Frontier], p: SelectionParams) -> FloatArray:
    """log of exp(unexplored_rate / T) · exp(unoccupied_rate / T), per frontier."""
    unexplored = sample_along(view.spec, view.unexplored, frontiers, p.unexplored_len_m)
    unoccupied = 1.0 - sample_along(view.spec, view.occupied, frontiers, p.unoccupied_len_m)
    return np.asarray(unexplored / p.unexplored_temp + unoccupied / p.unoccupied_temp)


def value_inputs(view: MapView, frontiers: list[Frontier], p: SelectionParams) -> tuple[FloatArray, FloatArray]:
    """Per frontier: (value at its point, mean value along its normal)."""
    if view.values is None:
        zeros = np.zeros(len(frontiers))
        return zeros, zeros
    cells = np.array([f.cell for f in frontiers])
    at_point = np.asarray(view.values[cells[:, 0], cells[:, 1]], dtype=np.float64)
    return at_point, sample_along(view.spec, view.values, frontiers, p.value_len_m)


def log_weights(
    view: MapView,
    frontiers: list[Frontier],
    distances_m: FloatArray,
    use_values: bool,
    p: SelectionParams,
) -> FloatArray:
    w = exploration_terms(view, frontiers, p) - distances_m / p.distance_scale_m
    if use_values:
        at_point, along = value_inputs(view, frontiers, p)
        w = w + at_point / p.point_value_temp + along / p.normal_value_temp
    return np.asarray(w)


def _probabilities(log_w: FloatArray) -> FloatArray:
    w = np.exp(log_w - np.max(log_w))
    return np.asarray(w / w.sum())


def _distances(frontiers: list[Frontier], robot_xy: tuple[float, float], distances_m: FloatArray | None) -> FloatArray:
    if distances_m is not None:
        return distances_m
    pts = np.array([f.xy for f in frontiers])
    return np.asarray(np.linalg.norm(pts - np.asarray(robot_xy), axis=1))


def frontier_probabilities(
    view: MapView,
    frontiers: list[Frontier],
    robot_xy: tuple[float, float],
    step: int,
    params: SelectionParams | None = None,
    distances_m: FloatArray | None = None,
) -> FloatArray:
    """Sampling probability of each frontier at this step (see the module docstring).
    ``distances_m`` overrides the straight-line robot-frontier distance (e.g. path length)."""
    p = params or SelectionParams()
    distances_m = _distances(frontiers, robot_xy, distances_m)
    use_values = step >= p.value_free_steps
    if use_values:
        at_point, along = value_inputs(view, frontiers, p)
        if not (np.any(at_point) or np.any(along)):
            return np.full(len(frontiers), 1.0 / len(frontiers))
    return _probabilities(log_weights(view, frontiers, distances_m, use_values, p))


def best_frontier(
    view: MapView,
    frontiers: list[Frontier],
    robot_xy: tuple[float, float],
    params: SelectionParams | None = None,
    distances_m: FloatArray | None = None,
) -> int:
    """Index of the frontier with the largest exploration weight, value terms left out; ties
    go to the smallest x, then the smallest y (the "best" rule; no randomness)."""
    p = params or SelectionParams()
    log_w = log_weights(view, frontiers, _distances(frontiers, robot_xy, distances_m), False, p)
    xy = np.array([f.xy for f in frontiers], dtype=np.float64)
    order = np.lexsort((xy[:, 1], xy[:, 0], -log_w))  # last key first: weight, then x, then y
    return int(order[0])


def select_frontier(
    view: MapView,
    frontiers: list[Frontier],
    robot_xy: tuple[float, float],
    robot_yaw: float,
    step: int,
    rng: np.random.Generator,
    params: SelectionParams | None = None,
    distances_m: FloatArray | None = None,
    rule: FrontierRule = "sample",
) -> Choice | None:
    """The next frontier by ``rule`` (sampled, or the best one); None when there is none
    (the caller turns or stops). Only the "sample" rule draws from ``rng``, once."""
    if not frontiers:
        return None
    if check_rule(rule) == "best":
        index = best_frontier(view, frontiers, robot_xy, params, distances_m)
        probs = np.zeros(len(frontiers))
        probs[index] = 1.0
    else:
        probs = frontier_probabilities(view, frontiers, robot_xy, step, params, distances_m)
        index = int(rng.choice(len(frontiers), p=probs))
    f = frontiers[index]
    default = heading_to((0.0, 0.0), f.normal, robot_yaw)
    heading = heading_to(f.viewpoint, f.xy, default)
    return Choice(index, f, f.viewpoint, heading, probs)
