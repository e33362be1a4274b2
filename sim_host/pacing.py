"""Wall-clock pacing of the simulated clock, for a person watching a live viewer.

In sim mode an episode runs as fast as the robots decide (a 2-robot demo: about 30 sim
seconds per wall second on two cores), far faster than a viewer can draw or a person can
follow. A :class:`Pacer` holds each released observation until the wall clock has reached
its sim time divided by ``pace`` (sim seconds per wall second), counted from the first
observation it held. It only delays replies the scheduler has already decided (with their
marks): the episode's result is the same paced or not.
"""

from __future__ import annotations

import asyncio


class Pacer:
    """``pace`` sim seconds per wall second; 0 lets the episode run unpaced."""

    def __init__(self, pace: float) -> None:
        self.pace = pace
        self._origin: float | None = None  # loop time at which the sim clock read 0

    def delay(self, t: float, now: float) -> float:
        """Seconds an observation stamped ``t`` waits at loop time ``now`` (0 when unpaced)."""
        if self.pace <= 0:
            return 0.0
        if self._origin is None:
            self._origin = now - t / self.pace
        return max(0.0, self._origin + t / self.pace - now)

    async def wait(self, t: float) -> None:
        seconds = self.delay(t, asyncio.get_running_loop().time())
        if seconds > 0:
            await asyncio.sleep(seconds)
