"""Coverage of conformal thresholds on labelled pairs, with a scene-clustered bootstrap.

Pairs from one scene share its objects, rooms and targets, so they are not independent
draws: the interval resamples whole scenes (with replacement, ``n_boot`` times, from a
seeded generator) and recomputes each option's coverage, the share of that option's
pairs whose prediction set holds the true option. The interval is the 2.5 and 97.5
percentiles of those recomputed coverages.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from agents.conformal import Thresholds

OPTIONS = ("A", "B")


@dataclass(frozen=True)
class Labelled:
    """One judged calibration pair: its scene, its true option, the judge's probabilities."""

    scene: str
    option: str
    probabilities: dict[str, float]


@dataclass(frozen=True)
class OptionCoverage:
    option: str
    coverage: float
    low: float
    high: float
    target: float
    n: int
    scenes: int

    def line(self) -> str:
        verdict = "meets" if self.coverage >= self.target else "below"
        return (
            f"{self.option}: coverage {self.coverage:.3f} (95 % scene-bootstrap interval "
            f"{self.low:.3f}-{self.high:.3f}; n={self.n} pairs in {self.scenes} scenes), "
            f"target >= {self.target:.2f}: {verdict}"
        )


def covered(th: Thresholds, row: Labelled) -> bool:
    """Whether the prediction set among A and B holds the pair's true option."""
    return th.keeps(row.option, row.probabilities.get(row.option, 0.0))


def option_coverage(
    th: Thresholds, rows: Sequence[Labelled], option: str, rng: np.random.Generator, n_boot: int = 2000
) -> OptionCoverage:
    """One option's coverage over ``rows`` and its scene-clustered bootstrap interval."""
    target = round(1.0 - (th.eps1_a if option == "A" else th.eps1_b), 12)
    mine = [r for r in rows if r.option == option]
    if not mine:
        nan = float("nan")
        return OptionCoverage(option, nan, nan, nan, target, 0, 0)
    scenes = sorted({r.scene for r in mine})
    hits = np.zeros(len(scenes))
    counts = np.zeros(len(scenes))
    for r in mine:
        i = scenes.index(r.scene)
        hits[i] += covered(th, r)
        counts[i] += 1
    draws = rng.integers(0, len(scenes), size=(n_boot, len(scenes)))
    boot = hits[draws].sum(axis=1) / counts[draws].sum(axis=1)
    low, high = np.percentile(boot, [2.5, 97.5])
    point = float(hits.sum() / counts.sum())
    return OptionCoverage(option, point, float(low), float(high), target, len(mine), len(scenes))


def check(th: Thresholds, rows: Sequence[Labelled], seed: int = 0, n_boot: int = 2000) -> list[OptionCoverage]:
    """A and B coverage of ``th`` on ``rows``, each with its interval (seeded, reproducible)."""
    rng = np.random.default_rng([seed, 28])
    return [option_coverage(th, rows, o, rng, n_boot) for o in OPTIONS]


def mean_set_size(th: Thresholds, rows: Sequence[Labelled]) -> float:
    sizes = [sum(th.keeps(o, r.probabilities.get(o, 0.0)) for o in OPTIONS) for r in rows]
    return float(np.mean(sizes)) if sizes else float("nan")
