"""Semantic value maps (EUC's and the paper's SV), one set of layers per question.

* :class:`MeanLayer`: the agent's own value (EUC's local × global), written as a running
  mean into a 1 m disc at the observed position. The map is 2D, so EUC's "max over
  height" is implicit: one value per floor cell.
* :class:`MaxLayer`: the communicated value SV_com from received messages, written with
  max so that repeated messages about the same place do not dilute each other.
* :class:`QuestionValues`: both layers of one question; SV = max(own, com).
* :class:`ValueMaps`: all questions of an agent; the final map is the mean of SV over a
  given list of open questions, Gaussian-smoothed with σ = 5 voxels.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np
from scipy import ndimage

from agents.mapping.discs import disc_window
from commcp_runtime.grid import FloatArray, GridSpec

DEFAULT_RADIUS_M = 1.0
DEFAULT_SIGMA_CELLS = 5.0


def smooth(values: FloatArray, sigma_cells: float = DEFAULT_SIGMA_CELLS) -> FloatArray:
    """Gaussian smoothing (``nearest`` borders: a value at the map edge is not pulled
    towards zero by cells that do not exist)."""
    if sigma_cells <= 0:
        return values.copy()
    return np.asarray(ndimage.gaussian_filter(values, sigma=sigma_cells, mode="nearest"))


def _disc(spec: GridSpec, xy: tuple[float, float], radius_m: float) -> tuple[tuple[slice, slice], np.ndarray]:
    sl, (cx, cy) = disc_window(spec, xy[0], xy[1], radius_m)
    inside = (cx[:, None] - xy[0]) ** 2 + (cy[None, :] - xy[1]) ** 2 <= radius_m**2
    return sl, inside


class MeanLayer:
    """A running mean per cell of every value written over it."""

    def __init__(self, spec: GridSpec) -> None:
        self.spec = spec
        self._sum = spec.zeros_xy(np.float64)
        self._count = spec.zeros_xy(np.float64)

    def write_disc(self, xy: tuple[float, float], value: float, radius_m: float = DEFAULT_RADIUS_M) -> None:
        sl, inside = _disc(self.spec, xy, radius_m)
        self._sum[sl][inside] += value
        self._count[sl][inside] += 1.0

    def values(self) -> FloatArray:
        """Mean value per cell; 0 where nothing was written."""
        out = self.spec.zeros_xy(np.float64)
        seen = self._count > 0
        out[seen] = self._sum[seen] / self._count[seen]
        return out

    def smoothed(self, sigma_cells: float = DEFAULT_SIGMA_CELLS) -> FloatArray:
        return smooth(self.values(), sigma_cells)


class MaxLayer:
    """The largest value per cell written over it (0 where nothing was written)."""

    def __init__(self, spec: GridSpec) -> None:
        self.spec = spec
        self._max = spec.zeros_xy(np.float64)
        self._written = spec.zeros_xy(np.bool_)

    def write_disc(self, xy: tuple[float, float], value: float, radius_m: float = DEFAULT_RADIUS_M) -> None:
        sl, inside = _disc(self.spec, xy, radius_m)
        window, written = self._max[sl], self._written[sl]
        # Negative values (a log of a small count) must still win over "never written".
        window[inside] = np.where(written[inside], np.maximum(window[inside], value), value)
        written[inside] = True

    def values(self) -> FloatArray:
        return self._max.copy()

    def smoothed(self, sigma_cells: float = DEFAULT_SIGMA_CELLS) -> FloatArray:
        return smooth(self.values(), sigma_cells)


class QuestionValues:
    """Own (running mean) and communicated (max) value layers of one question."""

    def __init__(self, spec: GridSpec) -> None:
        self.own = MeanLayer(spec)
        self.com = MaxLayer(spec)

    def combined(self) -> FloatArray:
        """SV = max(own, com), unsmoothed."""
        return np.maximum(self.own.values(), self.com.values())


class ValueMaps:
    """Value layers of every question an agent tracks, created on first use."""

    def __init__(self, spec: GridSpec, sigma_cells: float = DEFAULT_SIGMA_CELLS) -> None:
        self.spec = spec
        self.sigma_cells = sigma_cells
        self._questions: dict[str, QuestionValues] = {}

    def question(self, question_id: str) -> QuestionValues:
        if question_id not in self._questions:
            self._questions[question_id] = QuestionValues(self.spec)
        return self._questions[question_id]

    def write_own(
        self,
        question_id: str,
        xy: tuple[float, float],
        value: float,
        radius_m: float = DEFAULT_RADIUS_M,
    ) -> None:
        self.question(question_id).own.write_disc(xy, value, radius_m)

    def write_com(
        self,
        question_id: str,
        xy: tuple[float, float],
        value: float,
        radius_m: float = DEFAULT_RADIUS_M,
    ) -> None:
        self.question(question_id).com.write_disc(xy, value, radius_m)

    def final(self, open_questions: Iterable[str]) -> FloatArray:
        """Mean over the open questions of SV = max(own, com), Gaussian-smoothed; all
        zeros when no question is open."""
        ids = list(open_questions)
        if not ids:
            return self.spec.zeros_xy(np.float64)
        total = self.spec.zeros_xy(np.float64)
        for qid in ids:
            total += self.question(qid).combined()
        return smooth(total / len(ids), self.sigma_cells)
