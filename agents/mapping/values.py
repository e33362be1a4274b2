"""Semantic value maps (EUC's and the paper's SV), one set of layers per question.

* :class:`MeanLayer`: the agent's own value (EUC's local × global), written as a running
  mean into a 1 m disc at the observed position. The map is 2D, so EUC's "max over
  height" is implicit: one value per floor cell.
* :class:`MaxLayer`: the communicated value SV_com from received messages, written with
  max so that repeated messages about the same place do not dilute each other.
* :class:`QuestionValues`: both layers of one question; SV = max(own, com).
* :class:`ValueMaps`: all questions of an agent; the final map is the mean of SV over a
  given list of open questions, Gaussian-smoothed with σ = 5 voxels.

:meth:`ValueMaps.final` is incremental: it keeps the last few final maps (per ordered list
of questions) and, after disc writes, recomputes only the windows they reach — the written
cells' mean, then the smoothing over those cells grown by the filter's radius, from an
input window grown by the radius again. Every cell is computed by the same operations on
the same values as a whole-grid pass (``gaussian_filter`` is the two ``gaussian_filter1d``
passes used here, and a filtered cell depends only on the cells within its radius), so the
maps are bit-identical to recomputing everything.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage

from agents.mapping.discs import disc_window
from commcp_runtime.grid import FloatArray, GridSpec

DEFAULT_RADIUS_M = 1.0
DEFAULT_SIGMA_CELLS = 5.0
GAUSSIAN_TRUNCATE = 4.0  # scipy's default: the kernel reaches int(4 σ + 0.5) cells
CACHED_FINALS = 8  # final maps kept, one per ordered list of open questions and layers (with messages or without)
MAX_PENDING = 32  # written windows remembered per cached map

Window = tuple[slice, slice]
OnWrite = Callable[[Window], None]


def smooth(values: FloatArray, sigma_cells: float = DEFAULT_SIGMA_CELLS) -> FloatArray:
    """Gaussian smoothing (``nearest`` borders: a value at the map edge is not pulled
    towards zero by cells that do not exist)."""
    if sigma_cells <= 0:
        return values.copy()
    return np.asarray(ndimage.gaussian_filter(values, sigma=sigma_cells, mode="nearest", truncate=GAUSSIAN_TRUNCATE))


def smoothing_radius(sigma_cells: float) -> int:
    """Cells the smoothing kernel reaches on each side (scipy's rule)."""
    return int(GAUSSIAN_TRUNCATE * float(sigma_cells) + 0.5) if sigma_cells > 0 else 0


def _disc(spec: GridSpec, xy: tuple[float, float], radius_m: float) -> tuple[Window, np.ndarray]:
    sl, (cx, cy) = disc_window(spec, xy[0], xy[1], radius_m)
    inside = (cx[:, None] - xy[0]) ** 2 + (cy[None, :] - xy[1]) ** 2 <= radius_m**2
    return sl, inside


class MeanLayer:
    """A running mean per cell of every value written over it."""

    def __init__(self, spec: GridSpec, on_write: OnWrite | None = None) -> None:
        self.spec = spec
        self._sum = spec.zeros_xy(np.float64)
        self._count = spec.zeros_xy(np.float64)
        self._on_write = on_write

    def write_disc(self, xy: tuple[float, float], value: float, radius_m: float = DEFAULT_RADIUS_M) -> None:
        sl, inside = _disc(self.spec, xy, radius_m)
        self._sum[sl][inside] += value
        self._count[sl][inside] += 1.0
        if self._on_write is not None:
            self._on_write(sl)

    def values(self) -> FloatArray:
        """Mean value per cell; 0 where nothing was written."""
        return self.values_in((slice(0, self.spec.nx), slice(0, self.spec.ny)))

    def values_in(self, window: Window) -> FloatArray:
        """:meth:`values` of one window only."""
        total, count = self._sum[window], self._count[window]
        out = np.zeros(total.shape, dtype=np.float64)
        seen = count > 0
        out[seen] = total[seen] / count[seen]
        return out

    def smoothed(self, sigma_cells: float = DEFAULT_SIGMA_CELLS) -> FloatArray:
        return smooth(self.values(), sigma_cells)


class MaxLayer:
    """The largest value per cell written over it (0 where nothing was written)."""

    def __init__(self, spec: GridSpec, on_write: OnWrite | None = None) -> None:
        self.spec = spec
        self._max = spec.zeros_xy(np.float64)
        self._written = spec.zeros_xy(np.bool_)
        self._on_write = on_write

    def write_disc(self, xy: tuple[float, float], value: float, radius_m: float = DEFAULT_RADIUS_M) -> None:
        sl, inside = _disc(self.spec, xy, radius_m)
        window, written = self._max[sl], self._written[sl]
        # Negative values (a log of a small count) must still win over "never written".
        window[inside] = np.where(written[inside], np.maximum(window[inside], value), value)
        written[inside] = True
        if self._on_write is not None:
            self._on_write(sl)

    def values(self) -> FloatArray:
        return self._max.copy()

    @property
    def written_any(self) -> bool:
        return bool(self._written.any())

    def values_in(self, window: Window) -> FloatArray:
        return np.array(self._max[window], dtype=np.float64)

    def smoothed(self, sigma_cells: float = DEFAULT_SIGMA_CELLS) -> FloatArray:
        return smooth(self.values(), sigma_cells)


class QuestionValues:
    """Own (running mean) and communicated (max) value layers of one question."""

    def __init__(self, spec: GridSpec, on_write: OnWrite | None = None) -> None:
        self.own = MeanLayer(spec, on_write)
        self.com = MaxLayer(spec, on_write)

    def combined(self) -> FloatArray:
        """SV = max(own, com), unsmoothed."""
        return np.maximum(self.own.values(), self.com.values())

    def combined_in(self, window: Window) -> FloatArray:
        return np.maximum(self.own.values_in(window), self.com.values_in(window))


@dataclass
class _Final:
    """One cached final map: the mean over its questions, its smoothing and the windows
    written since."""

    mean: FloatArray
    smoothed: FloatArray
    sigma_cells: float
    pending: list[Window] = field(default_factory=list)


class ValueMaps:
    """Value layers of every question an agent tracks, created on first use."""

    def __init__(self, spec: GridSpec, sigma_cells: float = DEFAULT_SIGMA_CELLS) -> None:
        self.spec = spec
        self.sigma_cells = sigma_cells
        self._questions: dict[str, QuestionValues] = {}
        self._finals: dict[tuple[tuple[str, ...], bool], _Final] = {}  # by (questions, own layers only)
        self._whole: Window = (slice(0, spec.nx), slice(0, spec.ny))

    def question(self, question_id: str) -> QuestionValues:
        if question_id not in self._questions:
            self._questions[question_id] = QuestionValues(self.spec, self._written)
        return self._questions[question_id]

    def _written(self, window: Window) -> None:
        for cached in self._finals.values():
            # Many writes between two reads of a map: recompute it whole, once.
            cached.pending = [self._whole] if len(cached.pending) >= MAX_PENDING else [*cached.pending, window]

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
        zeros when no question is open. A fresh array (the cache is never handed out)."""
        return self._final(tuple(open_questions), own_only=False)

    def has_com(self, open_questions: Iterable[str]) -> bool:
        """Whether a partner's message was written into any of these questions' maps."""
        return any(q in self._questions and self._questions[q].com.written_any for q in open_questions)

    def final_own(self, open_questions: Iterable[str]) -> FloatArray:
        """:meth:`final` as it would be without partners' messages (own layers only)."""
        return self._final(tuple(open_questions), own_only=True)

    def _final(self, ids: tuple[str, ...], own_only: bool) -> FloatArray:
        """A final map, cached by its questions and layers and brought up to date by the
        windows written since (the same values as computing it whole)."""
        if not ids:
            return self.spec.zeros_xy(np.float64)
        key = (ids, own_only)
        cached = self._finals.get(key)
        if cached is None or cached.sigma_cells != self.sigma_cells:
            for qid in ids:
                self.question(qid)
            mean = self._mean(ids, self._whole, own_only)
            cached = _Final(mean, smooth(mean, self.sigma_cells), self.sigma_cells)
            self._finals.pop(key, None)
            if len(self._finals) >= CACHED_FINALS:
                del self._finals[next(iter(self._finals))]
            self._finals[key] = cached
        elif cached.pending:
            self._refresh(key, cached)
        return cached.smoothed.copy()

    def _mean(self, ids: tuple[str, ...], window: Window, own_only: bool = False) -> FloatArray:
        """Mean over ``ids`` of SV in ``window`` (summed in the order of ``ids``); of the own
        layers only with ``own_only``."""
        wx, wy = window
        total = np.zeros((wx.stop - wx.start, wy.stop - wy.start), dtype=np.float64)
        for qid in ids:
            layers = self._questions[qid]
            total += layers.own.values_in(window) if own_only else layers.combined_in(window)
        return total / len(ids)

    def _refresh(self, key: tuple[tuple[str, ...], bool], cached: _Final) -> None:
        """Bring a cached final map up to date after writes to ``cached.pending``."""
        written = merge_windows(cached.pending)
        cached.pending = []
        for window in written:
            cached.mean[window] = self._mean(key[0], window, key[1])
        reach = smoothing_radius(self.sigma_cells)
        grown = merge_windows([_grow(self.spec, w, reach) for w in written])
        # Filtering a window costs its input window plus the output rows of that input.
        cost = sum(_area(_grow(self.spec, w, reach)) * 2 for w in grown)
        if cost >= 2 * self.spec.nx * self.spec.ny:
            cached.smoothed = smooth(cached.mean, self.sigma_cells)
            return
        for out in grown:
            cached.smoothed[out] = _smooth_window(self.spec, cached.mean, out, self.sigma_cells, reach)


def merge_windows(windows: list[Window]) -> list[Window]:
    """The windows with duplicates dropped and any two merged into their bounding window
    when that is no larger than the two together (so overlapping writes are done once)."""
    out: list[Window] = []
    for w in windows:
        while True:
            for i, o in enumerate(out):
                box = _union(w, o)
                if _area(box) <= _area(w) + _area(o):
                    w = box
                    del out[i]
                    break
            else:
                break
        out.append(w)
    return out


def _union(a: Window, b: Window) -> Window:
    return (
        slice(min(a[0].start, b[0].start), max(a[0].stop, b[0].stop)),
        slice(min(a[1].start, b[1].start), max(a[1].stop, b[1].stop)),
    )


def _grow(spec: GridSpec, window: Window, cells: int) -> Window:
    """``window`` grown by ``cells`` on every side, clipped to the grid."""
    wx, wy = window
    return (
        slice(max(0, wx.start - cells), min(spec.nx, wx.stop + cells)),
        slice(max(0, wy.start - cells), min(spec.ny, wy.stop + cells)),
    )


def _area(window: Window) -> int:
    return int((window[0].stop - window[0].start) * (window[1].stop - window[1].start))


def _smooth_window(spec: GridSpec, values: FloatArray, out: Window, sigma: float, reach: int) -> FloatArray:
    """``smooth(values)[out]``, from the input window ``out`` grown by ``reach``: the two
    passes of ``gaussian_filter``, the second one only over the rows of ``out``."""
    if sigma <= 0:
        return np.array(values[out], dtype=np.float64)
    src = _grow(spec, out, reach)
    block = values[src]
    rows = ndimage.gaussian_filter1d(block, sigma, axis=0, mode="nearest", truncate=GAUSSIAN_TRUNCATE)
    r0, c0 = out[0].start - src[0].start, out[1].start - src[1].start
    rows = rows[r0 : r0 + out[0].stop - out[0].start]
    both = ndimage.gaussian_filter1d(rows, sigma, axis=1, mode="nearest", truncate=GAUSSIAN_TRUNCATE)
    return np.asarray(both[:, c0 : c0 + out[1].stop - out[1].start])
