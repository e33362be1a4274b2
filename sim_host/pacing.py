"""Wall-clock pacing of the simulated clock, for a person watching a live viewer.

In sim mode an episode runs as fast as the robots decide (a 2-robot demo: about 30 sim
seconds per wall second on two cores), far faster than a viewer can draw or a person can
follow. A :class:`Pacer` holds each released observation until the wall clock has reached
its sim time divided by ``pace`` (sim seconds per wall second), counted from the first
observation it held. It only delays replies the scheduler has already decided (with their
marks): the episode's result is the same paced or not.

With a ``warmup_s``, the observations stamped with the first sim time go at once and every
later one waits ``warmup_s`` more: the robots' first frames and maps reach the viewer,
which builds its views from them (software WebGL took about 6 s for that here, during
which it drew nothing new), before the clock starts to run.
"""

from __future__ import annotations

import asyncio


class Pacer:
    """``pace`` sim seconds per wall second; 0 lets the episode run unpaced."""

    def __init__(self, pace: float, warmup_s: float = 0.0) -> None:
        self.pace, self.warmup_s = pace, warmup_s
        self._origin: float | None = None  # loop time at which the sim clock read 0
        self._first = 0.0  # the first sim time held: its observations do not wait

    def delay(self, t: float, now: float) -> float:
        """Seconds an observation stamped ``t`` waits at loop time ``now`` (0 when unpaced)."""
        if self.pace <= 0:
            return 0.0
        if self._origin is None:
            self._origin, self._first = now - t / self.pace + self.warmup_s, t
        if t <= self._first:
            return 0.0
        return max(0.0, self._origin + t / self.pace - now)

    async def wait(self, t: float) -> None:
        seconds = self.delay(t, asyncio.get_running_loop().time())
        if seconds > 0:
            await asyncio.sleep(seconds)
