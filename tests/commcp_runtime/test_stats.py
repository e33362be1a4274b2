"""Timings: percentiles of a run's durations in bounded memory."""

from __future__ import annotations

import math

from commcp_runtime.stats import Timings


def test_percentiles_by_nearest_rank() -> None:
    t = Timings()
    for ms in range(1, 101):
        t.add(ms / 1000)
    assert t.percentile(0.5) == 0.05 and t.percentile(0.99) == 0.099 and t.percentile(1.0) == 0.1
    assert t.summary_ms() == "n 100, p50 50.00 ms, p99 99.00 ms"


def test_memory_stays_bounded_and_the_figures_those_of_the_whole_run() -> None:
    t = Timings(limit=64)
    for i in range(10_000):
        t.add(i / 10_000)
    assert t.count == 10_000 and len(t.values) <= 64
    assert abs(t.percentile(0.5) - 0.5) < 0.05  # every part of the run still represented


def test_nothing_measured_is_nan_and_missing_values_are_skipped() -> None:
    t = Timings()
    t.add(None)
    t.add(float("inf"))
    assert t.count == 0 and math.isnan(t.percentile(0.5))
