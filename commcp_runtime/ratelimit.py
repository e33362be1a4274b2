"""Warnings that a peer can provoke at will (malformed, forged or conflicting input), logged
at a bounded rate with a counter, so that a flood of bad publications cannot flood the log.

:class:`Throttled` logs the first ``burst`` occurrences of each kind, then at most one line
per ``every_s`` seconds, each saying how many were left unlogged since the last; its
``counts`` holds every occurrence of every kind, logged or not.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field

BURST = 5
EVERY_S = 10.0


@dataclass
class Throttled:
    """A rate-limited warning per kind, with a count of every occurrence."""

    log: logging.Logger
    burst: int = BURST
    every_s: float = EVERY_S
    clock: Callable[[], float] = time.monotonic
    counts: dict[str, int] = field(default_factory=dict)
    _suppressed: dict[str, int] = field(default_factory=dict)
    _next_at: dict[str, float] = field(default_factory=dict)

    def warn(self, kind: str, fmt: str, *args: object) -> None:
        """Count one ``kind`` and log ``fmt % args`` unless over the rate."""
        n = self.counts[kind] = self.counts.get(kind, 0) + 1
        now = self.clock()
        if n > self.burst and now < self._next_at.get(kind, 0.0):
            self._suppressed[kind] = self._suppressed.get(kind, 0) + 1
            return
        if n > self.burst:
            self._next_at[kind] = now + self.every_s
        skipped = self._suppressed.pop(kind, 0)
        suffix = f" ({kind}: {n} so far, {skipped} not logged since the last line)" if n > self.burst else ""
        self.log.warning(fmt + "%s", *args, suffix)

    def count(self, kind: str) -> int:
        return self.counts.get(kind, 0)
