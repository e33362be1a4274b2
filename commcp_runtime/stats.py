"""Small running figures a process reports at its end (latencies, queue times)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field


@dataclass
class Timings:
    """Durations in seconds. Keeps every value up to ``limit``; then every 2nd, 4th, ... one
    (halving what it keeps each time it fills), so the figures stay those of the whole run
    in bounded memory, without a random choice."""

    limit: int = 16_384
    values: list[float] = field(default_factory=list)
    count: int = 0
    stride: int = 1

    def add(self, seconds: float | None) -> None:
        if seconds is None or not math.isfinite(seconds):
            return
        self.count += 1
        if self.count % self.stride:
            return
        if len(self.values) >= self.limit:
            self.values, self.stride = self.values[::2], self.stride * 2
        self.values.append(seconds)

    def percentile(self, q: float) -> float:
        """The ``q``-quantile (0..1, nearest rank) in seconds; nan when empty."""
        if not self.values:
            return math.nan
        ordered = sorted(self.values)
        return ordered[min(len(ordered) - 1, max(0, math.ceil(q * len(ordered)) - 1))]

    def summary_ms(self) -> str:
        """``"n N, p50 X ms, p99 Y ms"`` (the form the scaling benchmark reads)."""
        return f"n {self.count}, p50 {self.percentile(0.5) * 1e3:.2f} ms, p99 {self.percentile(0.99) * 1e3:.2f} ms"
