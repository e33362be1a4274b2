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

Every random draw comes from the caller's ``np.random.Generator``. Approaching goals more
than 3 m away in 3 m steps is the simulator's job; this returns the goal only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from commcp_runtime.mapping.frontiers import Frontier, heading_to
from commcp_runtime.mapping.grid import BoolArray, FloatArray, GridSpec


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
    """The chosen frontier, where to stand and which way to face, and the sampling
    probabilities of all frontiers (for logs and visualisation)."""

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


def sample_along(
    spec: GridSpec, grid: np.ndarray, frontier: Frontier, length_m: float
) -> np.ndarray:
    """Grid values at one-cell steps from the frontier point along its normal (the point
    itself excluded), for the samples that fall inside the grid."""
    n = spec.cells(length_m)
    steps = np.arange(1, n + 1, dtype=np.float64) * spec.voxel
    pts = np.asarray(frontier.xy) + np.outer(steps, frontier.normal)
    cells = spec.world_to_cell(pts)
    cells = cells[spec.in_bounds(cells)]
    return np.asarray(grid[cells[:, 0], cells[:, 1]])


def _mean(x: np.ndarray) -> float:
    return float(np.mean(x)) if len(x) else 0.0


def exploration_terms(view: MapView, f: Frontier, p: SelectionParams) -> float:
    """log of exp(unexplored_rate / T) · exp(unoccupied_rate / T)."""
    unexplored = _mean(sample_along(view.spec, view.unexplored, f, p.unexplored_len_m))
    unoccupied = 1.0 - _mean(sample_along(view.spec, view.occupied, f, p.unoccupied_len_m))
    return unexplored / p.unexplored_temp + unoccupied / p.unoccupied_temp


def value_inputs(view: MapView, f: Frontier, p: SelectionParams) -> tuple[float, float]:
    """(value at the frontier point, mean value along its normal)."""
    if view.values is None:
        return (0.0, 0.0)
    at_point = float(view.values[f.cell[0], f.cell[1]])
    return at_point, _mean(sample_along(view.spec, view.values, f, p.value_len_m))


def log_weights(
    view: MapView,
    frontiers: list[Frontier],
    distances_m: FloatArray,
    use_values: bool,
    p: SelectionParams,
) -> FloatArray:
    out = np.empty(len(frontiers))
    for i, f in enumerate(frontiers):
        w = exploration_terms(view, f, p) - distances_m[i] / p.distance_scale_m
        if use_values:
            at_point, along = value_inputs(view, f, p)
            w += at_point / p.point_value_temp + along / p.normal_value_temp
        out[i] = w
    return out


def _probabilities(log_w: FloatArray) -> FloatArray:
    w = np.exp(log_w - np.max(log_w))
    return np.asarray(w / w.sum())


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
    if distances_m is None:
        pts = np.array([f.xy for f in frontiers])
        distances_m = np.linalg.norm(pts - np.asarray(robot_xy), axis=1)
    use_values = step >= p.value_free_steps
    if use_values:
        inputs = [value_inputs(view, f, p) for f in frontiers]
        if all(a == 0.0 and b == 0.0 for a, b in inputs):
            return np.full(len(frontiers), 1.0 / len(frontiers))
    return _probabilities(log_weights(view, frontiers, distances_m, use_values, p))


def select_frontier(
    view: MapView,
    frontiers: list[Frontier],
    robot_xy: tuple[float, float],
    robot_yaw: float,
    step: int,
    rng: np.random.Generator,
    params: SelectionParams | None = None,
    distances_m: FloatArray | None = None,
) -> Choice | None:
    """Sample the next frontier; None when there is none (the caller turns or stops)."""
    if not frontiers:
        return None
    probs = frontier_probabilities(view, frontiers, robot_xy, step, params, distances_m)
    index = int(rng.choice(len(frontiers), p=probs))
    f = frontiers[index]
    default = heading_to((0.0, 0.0), f.normal, robot_yaw)
    heading = heading_to(f.viewpoint, f.xy, default)
    return Choice(index, f, f.viewpoint, heading, probs)
