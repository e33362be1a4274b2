"""Reliability of reported confidences: equal-width confidence bins, accuracy per bin, ECE.

A *reliability diagram* plots, per confidence bin, the accuracy of the predictions whose
top probability fell in it against the bin's mean confidence; a calibrated model lies on
the diagonal. The *expected calibration error* is the count-weighted mean distance from
it (:func:`inference_worker.backends.standin.expected_calibration_error`, whose binning
:func:`reliability_bins` repeats: bin ``b`` holds ``b / n <= c < (b + 1) / n``, the top
bin includes 1).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from inference_worker.backends.standin import expected_calibration_error

DEFAULT_BINS = 10


@dataclass(frozen=True)
class Bin:
    """One confidence bin: its edges, how many predictions, their mean confidence and
    accuracy (NaN for an empty bin)."""

    lo: float
    hi: float
    count: int
    confidence: float
    accuracy: float


@dataclass(frozen=True)
class Reliability:
    """Accuracy, mean confidence, ECE and bins of one set of predictions."""

    n: int
    accuracy: float
    confidence: float
    ece: float
    bins: tuple[Bin, ...]

    def populated(self, min_count: int = 1) -> list[Bin]:
        return [b for b in self.bins if b.count >= min_count]


def bin_index(confidences: Sequence[float] | NDArray[np.float64], bins: int = DEFAULT_BINS) -> NDArray[np.int64]:
    """The bin of each confidence (the same rule as ``expected_calibration_error``)."""
    conf = np.asarray(confidences, dtype=np.float64)
    return np.asarray(np.minimum((conf * bins).astype(np.int64), bins - 1), dtype=np.int64)


def reliability_bins(confidences: Sequence[float], correct: Sequence[bool], bins: int = DEFAULT_BINS) -> list[Bin]:
    """Count, mean confidence and accuracy per equal-width confidence bin."""
    if len(confidences) != len(correct):
        raise ValueError(f"{len(confidences)} confidences for {len(correct)} outcomes")
    conf = np.asarray(confidences, dtype=np.float64)
    hits = np.asarray(correct, dtype=np.float64)
    index = bin_index(conf, bins)
    out = []
    for b in range(bins):
        mask = index == b
        n = int(mask.sum())
        out.append(
            Bin(
                b / bins,
                (b + 1) / bins,
                n,
                float(conf[mask].mean()) if n else math.nan,
                float(hits[mask].mean()) if n else math.nan,
            )
        )
    return out


def reliability(confidences: Sequence[float], correct: Sequence[bool], bins: int = DEFAULT_BINS) -> Reliability:
    """Everything a reliability table shows, for one set of (confidence, correct) pairs."""
    table = reliability_bins(confidences, correct, bins)
    n = len(confidences)
    if n == 0:
        return Reliability(0, math.nan, math.nan, math.nan, tuple(table))
    return Reliability(
        n,
        float(np.mean(np.asarray(correct, dtype=np.float64))),
        float(np.mean(confidences)),
        expected_calibration_error(list(confidences), list(correct), bins),
        tuple(table),
    )


def fmt(value: float, digits: int = 3) -> str:
    """A table cell: ``-`` for NaN."""
    return "-" if math.isnan(value) else f"{value:.{digits}f}"


def bins_table(rows: dict[str, Reliability], min_count: int = 1) -> str:
    """A Markdown table: one row per bin, count / confidence / accuracy per named series."""
    names = list(rows)
    head = "| confidence bin | " + " | ".join(f"{n}: count | conf | acc" for n in names) + " |"
    rule = "|---|" + "---:|---:|---:|" * len(names)
    lines = [head, rule]
    first = next(iter(rows.values()))
    for b, edge in enumerate(first.bins):
        if all(r.bins[b].count < min_count for r in rows.values()):
            continue
        cells = []
        for r in rows.values():
            x = r.bins[b]
            cells.append(f"{x.count} | {fmt(x.confidence)} | {fmt(x.accuracy)}" if x.count else "0 | - | -")
        lines.append(f"| {edge.lo:.1f}–{edge.hi:.1f} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def summary_table(rows: dict[str, Reliability], label: str = "set") -> str:
    """A Markdown table: n, accuracy, mean confidence and ECE per named set."""
    lines = [f"| {label} | n | accuracy | mean confidence | ECE |", "|---|---:|---:|---:|---:|"]
    lines += [
        f"| {name} | {r.n} | {fmt(r.accuracy)} | {fmt(r.confidence)} | {fmt(r.ece)} |" for name, r in rows.items()
    ]
    return "\n".join(lines)


@dataclass(frozen=True)
class Interval:
    lo: float
    hi: float

    def __str__(self) -> str:
        return f"{fmt(self.lo)}–{fmt(self.hi)}"


def cluster_bootstrap(
    correct: Sequence[bool], groups: Sequence[object], reps: int = 400, level: float = 0.9, seed: int = 0
) -> Interval:
    """A percentile interval of the accuracy, resampling whole groups with replacement.

    Queries of one group share their noise (the stand-in seeds its noise by content: every
    view of one question's evidence, every pair of one category pair), so the group, not
    the query, is the independent unit."""
    if len(correct) != len(groups):
        raise ValueError(f"{len(correct)} outcomes for {len(groups)} group labels")
    if not correct:
        return Interval(math.nan, math.nan)
    hits = np.asarray(correct, dtype=np.float64)
    keys: dict[object, int] = {}
    labels = np.array([keys.setdefault(g, len(keys)) for g in groups])
    sums = np.bincount(labels, weights=hits)
    sizes = np.bincount(labels).astype(np.float64)
    rng = np.random.default_rng(seed)
    pick = rng.integers(len(keys), size=(reps, len(keys)))
    accs = sums[pick].sum(axis=1) / sizes[pick].sum(axis=1)
    tail = (1.0 - level) / 2.0 * 100.0
    lo, hi = np.percentile(accs, [tail, 100.0 - tail])
    return Interval(float(lo), float(hi))
