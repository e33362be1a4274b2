"""Message factories the tests share: robots' publications with the fields a test cares
about as arguments and the rest fixed (run ``t``, sim time 0, a question about a tv)."""

from __future__ import annotations

from typing import Any

import numpy as np

from commcp_runtime.schema import (
    Action,
    AnswerRecord,
    CalibratedMessage,
    HistoryQuery,
    Rejoin,
    Request,
    SeenObject,
    SharedAnswer,
    Status,
)


def request(seq: int = 0, sender: str = "r1", run: str = "t", qid: str = "q1", target: str = "tv") -> Request:
    """A help request for ``target``."""
    return Request(run=run, sender=sender, seq=seq, sim_time=0.0, qid=qid, question="?", target_categories=(target,))


def status(seq: int = 0, sender: str = "r1", run: str = "t", step: int = 0, note: str = "") -> Status:
    """A status with nothing answered and nothing open."""
    return Status(run=run, sender=sender, seq=seq, sim_time=0.0, step=step, answered=(), open=(), note=note)


def seen(
    instance_id: int, category: str = "tv", colour: str = "red", position: tuple[float, float] = (1.0, 2.0)
) -> SeenObject:
    return SeenObject(category=category, colour=colour, position=position, probability=0.9, instance_id=instance_id)


def message(
    seq: int = 0,
    sender: str = "r1",
    recipient: str = "r0",
    *,
    run: str = "t",
    target: str = "tv",
    relevant: tuple[SeenObject, ...] = (),
    possible_targets: tuple[SeenObject, ...] = (),
    position: tuple[float, float] = (1.0, 2.0),
    text: str = "",
    sim_time: float = 0.0,
) -> CalibratedMessage:
    """A conformal message about q1 from ``sender`` to ``recipient``."""
    return CalibratedMessage(
        run=run,
        sender=sender,
        seq=seq,
        sim_time=sim_time,
        recipient=recipient,
        qid="q1",
        target=target,
        relevant=relevant,
        possible_targets=possible_targets,
        position=position,
        text=text,
        filter="conformal",
    )


def answer(
    seq: int = 0,
    sender: str = "r0",
    owner: str = "r1",
    *,
    run: str = "t",
    qid: str = "q1",
    letter: str = "B",
    confidence: float = 0.95,
    probabilities: tuple[float, ...] = (),
    relevance: float = 0.0,
    sim_time: float = 0.0,
) -> SharedAnswer:
    """``sender``'s answer to ``owner``'s question ``qid``."""
    return SharedAnswer(
        run=run,
        sender=sender,
        seq=seq,
        sim_time=sim_time,
        owner=owner,
        qid=qid,
        letter=letter,
        confidence=confidence,
        probabilities=probabilities,
        relevance=relevance,
    )


def step(
    seq: int,
    kind: str,
    sender: str = "r0",
    *,
    run: str = "t",
    goal: tuple[float, float] = (0.0, 0.0),
    yaw: float = 0.0,
    answers: tuple[AnswerRecord, ...] = (),
    comm_seq: int = -1,
    sent: tuple[int, ...] = (),
    images: bool = True,
) -> Action:
    """A robot's step (``observe``, ``move``, ``stop``); ``sent``: the seqs of the
    publications it reports (``comm_seq`` is then their highest unless given)."""
    return Action(
        run=run,
        sender=sender,
        seq=seq,
        sim_time=0.0,
        kind=kind,
        goal=goal,
        goal_yaw=yaw,
        answers=answers,
        message_seqs=sent,
        comm_seq=max((comm_seq, *sent)),
        images=images,
    )


def action(seq: int, kind: str, sender: str = "r0", **fields: Any) -> bytes:
    """:func:`step`, encoded as the sim host receives it."""
    return step(seq, kind, sender, **fields).to_bytes()


def span(first: int, last: int) -> bytes:
    """A history query for the seqs ``first..last``."""
    return HistoryQuery(first=first, last=last).to_bytes()


def rejoin(payloads: list[bytes], comm_seq: int, next_seq: int = 3, robot: str = "r0", run: str = "t") -> Rejoin:
    """The sim's rejoin reply to a restarted ``robot`` whose recorded publications are ``payloads``."""
    return Rejoin(
        run=run,
        sender="sim",
        seq=0,
        sim_time=3.0,
        robot=robot,
        state="rejoin",
        next_seq=next_seq,
        comm_seq=comm_seq,
        pose=(1.0, 1.0, 0.0),
        publications=np.frombuffer(b"".join(payloads), dtype=np.uint8),
        publication_sizes=np.array([len(p) for p in payloads], dtype=np.uint32),
        reason="",
    )
