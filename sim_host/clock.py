"""The simulated clock and conservative, time-ordered release of observations (docs/architecture.md, "Time").

Each robot is in one of three states:

* **thinking** at time t: it holds an observation stamped t and has not acted yet;
* **pending** at time t: it has acted; its next observation is stamped t and waits;
* **out**: it stopped, reached T_max or was lost.

Before its first action a robot counts as thinking at t = -1, so the first observations
are released only once every robot has joined.

A pending observation at t is released only when no live robot is thinking at a time
earlier than t (ties release together: a message sent at t is visible from
t + 1/message_rate, so equal times cannot influence each other). Messages are recorded
per sender with the time they become visible; an observation at t carries, per sender,
the highest ``seq`` visible at t ("marks"), and the agent waits for those before acting.
The result is a pure function of the robots' decisions, whatever their thinking speed.

In realtime mode nothing waits: observations are released at once and carry no marks.
"""

from __future__ import annotations

import asyncio
import bisect
from collections.abc import Callable
from dataclasses import dataclass, field

THINKING, PENDING, OUT = "thinking", "pending", "out"
FREE_DELAY = 1e-3


@dataclass
class _Robot:
    # Until its first action a robot "thinks" before the start: nobody is released until
    # every robot has joined (subscribed and acted) or was retired, so no publication is
    # sent before every partner listens.
    state: str = THINKING
    time: float = -1.0
    waiter: asyncio.Future[None] | None = None
    marks: dict[str, int] = field(default_factory=dict)


@dataclass
class _Outbox:
    """One sender's messages as (visible_from, seq), both non-decreasing."""

    times: list[float] = field(default_factory=list)
    seqs: list[int] = field(default_factory=list)

    def add(self, visible_from: float, seq: int) -> None:
        if self.seqs and seq <= self.seqs[-1]:
            return  # a retried action re-reports seqs already recorded
        # A later message never becomes visible before an earlier one.
        self.times.append(max(visible_from, self.times[-1] if self.times else visible_from))
        self.seqs.append(seq)

    def mark(self, t: float) -> int:
        i = bisect.bisect_right(self.times, t + 1e-9)
        return self.seqs[i - 1] if i else -1


class Scheduler:
    """Conservative discrete-event release of the robots' observations."""

    def __init__(
        self,
        robots: list[str],
        message_rate: float,
        realtime: bool = False,
        on_release: Callable[[float, str], None] | None = None,
    ) -> None:
        """``on_release(t, rid)`` is called at each release (a test's record of the order)."""
        self.message_rate = message_rate
        self.realtime = realtime
        self._robots = {rid: _Robot() for rid in robots}
        self._outboxes: dict[str, _Outbox] = {rid: _Outbox() for rid in robots}
        self._on_release = on_release

    @property
    def live(self) -> list[str]:
        return [rid for rid, r in self._robots.items() if r.state != OUT]

    def record_messages(self, rid: str, start: float, seqs: tuple[int, ...], comm_seq: int) -> float:
        """Charge ``seqs`` (sent back to back from ``start``); return the time after sending.

        Seqs up to ``comm_seq`` that are not charged are free publications (requests,
        status): those before the first charged one are visible just after ``start``
        (``FREE_DELAY``, so a robot released at the same instant never sees them: ties stay
        independent of wall-clock order), those after it with the last charged message.
        """
        box = self._outboxes[rid]
        interval = 1.0 / self.message_rate
        charged = sorted(seqs)
        first = charged[0] if charged else comm_seq + 1
        if min(first - 1, comm_seq) >= 0:
            box.add(start + FREE_DELAY, min(first - 1, comm_seq))
        t = start
        for seq in charged:
            t += interval
            box.add(t, seq)
        if charged and comm_seq > charged[-1]:
            box.add(t, comm_seq)
        return t

    def marks(self, rid: str, t: float) -> dict[str, int]:
        if self.realtime:
            return {}
        return {s: box.mark(t) for s, box in self._outboxes.items() if s != rid}

    async def advance(self, rid: str, t: float) -> dict[str, int]:
        """Robot ``rid`` acted; its next observation is at ``t``. Returns when released,
        with the marks taken at the moment of release (later actions cannot change them)."""
        robot = self._robots[rid]
        robot.state, robot.time = PENDING, t
        robot.waiter = asyncio.get_running_loop().create_future()
        waiter = robot.waiter
        self._release()
        await waiter
        return robot.marks

    def retire(self, rid: str, t: float | None = None) -> None:
        """Robot ``rid`` stopped, ran out of time or was lost: it no longer holds others back."""
        robot = self._robots[rid]
        if t is not None:
            robot.time = t
        robot.state = OUT
        if robot.waiter is not None and not robot.waiter.done():
            robot.waiter.set_result(None)
        self._release()

    def _release(self) -> None:
        pending = sorted((r.time, rid) for rid, r in self._robots.items() if r.state == PENDING)
        if not pending:
            return
        if self.realtime:
            for t, rid in pending:
                self._wake(rid, t)
            return
        earliest = pending[0][0]
        horizon = min((r.time for r in self._robots.values() if r.state == THINKING), default=float("inf"))
        if earliest > horizon + 1e-9:
            return
        # Only the earliest group: once released they think at `earliest`, holding later ones.
        for t, rid in pending:
            if t <= earliest + 1e-9:
                self._wake(rid, t)

    def _wake(self, rid: str, t: float) -> None:
        if self._on_release is not None:
            self._on_release(t, rid)
        robot = self._robots[rid]
        robot.marks = self.marks(rid, t)
        robot.state = THINKING
        if robot.waiter is not None and not robot.waiter.done():
            robot.waiter.set_result(None)
        robot.waiter = None
