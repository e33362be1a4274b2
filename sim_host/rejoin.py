"""What the sim host tells a (re)started agent about its robot (the ``rejoin`` reply)."""

from __future__ import annotations

import numpy as np

from commcp_runtime.schema import AnswerRecord, Rejoin
from sim_host.episode import RobotState


def rejoin_state(robot: RobotState, next_seq: int) -> tuple[str, str]:
    """The robot's state for a rejoin (``lost``, ``finished``, ``fresh`` or ``rejoin``) and why."""
    if robot.lost or robot.finished:
        state = "lost" if robot.lost else "finished"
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
    publications: bytes,
) -> Rejoin:
    """The reply: the robot's progress (``state`` and its reason), committed answers, past
    views and its publications as the record holds them (packed)."""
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
        publications=np.frombuffer(publications, dtype=np.uint8),
        reason=state[1],
    )
