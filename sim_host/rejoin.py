"""What the sim host tells a (re)started agent about its robot (the ``rejoin`` reply), and
whether a rejoin proves a restart.

Every agent process draws an instance nonce at start and sends it with its ``rejoin``
query (a :class:`~commcp_runtime.schema.RejoinQuery`). A rejoin (a robot that has acted,
taken over by a new process) is accepted only from an instance other than the one the sim
last saw for the robot, and only after the sim saw the robot's liveliness token vanish
since then (it waits ``PROOF_WAIT_S`` for that); it is counted once. The same instance
asking again (a retry) gets its reply and counts nothing; any other query is refused and
counted (``rejoin`` in the sim's refused steps), and changes nothing: no ``rejoined``
event, no grace cancelled, no contact.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from typing import Literal

from commcp_runtime.errors import SchemaError
from commcp_runtime.schema import AnswerRecord, Rejoin, RejoinQuery, ViewQuery
from commcp_runtime.schema.messages import RejoinState
from commcp_runtime.schema.transport import packed
from sim_host.episode import RobotState

log = logging.getLogger("sim")
PROOF_WAIT_S = 10.0  # how long a rejoin from a new instance waits to see the old one vanish
REJOIN_REFUSED = "rejoin refused (the sim host's log says why)"


def instance_of(payload: bytes) -> str:
    """The instance nonce a rejoin query carries (hex; empty for none); a SchemaError
    that says the rejoin is refused when ``payload`` is no :class:`RejoinQuery`."""
    try:
        return RejoinQuery.from_bytes(payload).instance
    except SchemaError as exc:
        raise SchemaError(f"rejoin refused: {exc}") from None


def view_index(payload: bytes, count: int, rid: str) -> int:
    """The past observation a ``view`` query of ``rid`` asks for (a :class:`ViewQuery`);
    a SchemaError unless it is one of the ``count`` there are."""
    try:
        index = ViewQuery.from_bytes(payload).index
    except SchemaError as exc:
        raise SchemaError(f"view query of {rid} wants an index 0..{count - 1}: {exc}") from None
    if index >= count:
        raise SchemaError(f"view query of {rid} wants an index 0..{count - 1}, got {index}")
    return index


# What the sim makes of a rejoin (Instances.verdict): a restart to count, the current instance
# again, a refusal (its old instance has not vanished), or a robot with nothing to take over.
Verdict = Literal["new", "same", "refused", "as-is"]


class Instances:
    """Per robot, the process instance the sim last accepted, and whether it was seen to vanish."""

    def __init__(self, robots: list[str]) -> None:
        self._current: dict[str, str] = dict.fromkeys(robots, "")
        self._died = {rid: asyncio.Event() for rid in robots}

    def vanished(self, rid: str) -> None:
        self._died[rid].set()

    async def verdict(self, rid: str, nonce: str, state: RejoinState, wait: float | None = None) -> Verdict:
        """``new`` (a restart: count it), ``same`` (the current instance again), ``refused``,
        or ``as-is`` for a robot with nothing to take over (its instance is recorded when fresh).
        ``wait`` defaults to ``PROOF_WAIT_S`` as it is at the call (a test may shorten it)."""
        if state != "rejoin":
            if state == "fresh" and nonce:
                self._current[rid] = nonce
            return "as-is"
        if nonce and nonce == self._current[rid]:
            return "same"
        died = self._died[rid]
        if not died.is_set():
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(died.wait(), PROOF_WAIT_S if wait is None else wait)
        if not died.is_set():
            return "refused"
        self._current[rid] = nonce
        died.clear()
        return "new"


def taken_over(robot: RobotState, grace: asyncio.Task[None] | None, next_seq: int) -> None:
    """A restarted agent takes ``robot`` over at action ``next_seq``: its grace ends."""
    if grace is not None:
        grace.cancel()
    robot.event("rejoined", f"a restarted agent took over at action {next_seq}")
    log.warning(
        "robot %s rejoins at %.1f s (action %d, %d observations to re-render)",
        robot.rid,
        robot.time,
        next_seq,
        len(robot.views) - 1,
    )


def rejoin_state(robot: RobotState, next_seq: int) -> tuple[RejoinState, str]:
    """The robot's state for a rejoin (``lost``, ``finished``, ``fresh`` or ``rejoin``) and why."""
    if robot.lost or robot.finished:
        state: RejoinState = "lost" if robot.lost else "finished"
        reason = robot.events[-1].reason if robot.lost and robot.events else state
        return state, reason
    if next_seq == 0:
        return "fresh", "no action yet"
    return "rejoin", f"takes over at action {next_seq}"


def rejoin_reply(
    run: str,
    robot: RobotState,
    state: tuple[str, str],
    next_seq: int,
    comm_seq: int,
    answers: tuple[AnswerRecord, ...],
    publications: list[bytes],
) -> Rejoin:
    """The reply: the robot's progress (``state`` and its reason), committed answers, past
    views and its publications as the record holds them."""
    data, sizes = packed(publications)
    return Rejoin(
        run=run,
        sender="sim",
        seq=0,
        sim_time=max(robot.time, 0.0),
        robot=robot.rid,
        state=state[0],
        next_seq=next_seq,
        comm_seq=comm_seq,
        pose=(robot.pose.x, robot.pose.y, robot.pose.yaw),
        answers=answers,
        views=tuple(robot.views),
        publications=data,
        publication_sizes=sizes,
        reason=state[1],
    )
