"""One episode's bookkeeping on the sim host: robot states, answers, scoring (pure, no bus).

Time charged per action (docs/architecture.md, "Time"): messages first (1 / message_rate each), then the
move (path length / speed), then turning in place at ``TURN_RATE`` rad/s; every action
costs at least ``MIN_ACTION_S`` so a robot that only turns still advances the clock.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

from commcp_runtime.files import write_atomic
from commcp_runtime.geometry import Pose2D, wrap_angle
from commcp_runtime.schema import (
    Action,
    AnswerRecord,
    EpisodeResult,
    GroundedQuestion,
    PastView,
    QuestionResult,
    RobotEvent,
    RobotResult,
)
from commcp_runtime.schema.codec import to_json
from commcp_runtime.wording import counted
from sim_host.message_precision import MessagePrecision

TURN_RATE = math.pi / 2
MIN_ACTION_S = 0.5


@dataclass
class RobotState:
    rid: str
    pose: Pose2D
    time: float = 0.0
    step: int = 0
    path_length: float = 0.0
    messages_sent: int = 0  # calibrated messages; shared answers (charged too) are counted apart
    answers_shared: int = 0
    frontier_with_messages: int = 0  # frontier choices on a value map holding messages
    frontier_changed: int = 0  # ... where the messages changed the chosen frontier
    finished: bool = False
    lost: bool = False
    trajectory: list[tuple[float, float, float]] = field(default_factory=list)
    views: list[PastView] = field(default_factory=list)  # one per observation served, for a rejoin
    rejoins: int = 0
    events: list[RobotEvent] = field(default_factory=list)
    stop_reason: str = ""  # see RobotResult.stop_reason
    coverage: float = -1.0  # share of its reachable floor seen when it stopped (sim_host.coverage)

    def event(self, kind: str, reason: str) -> RobotEvent:
        """Record a fault event at the robot's current simulated time."""
        ev = RobotEvent(kind=kind, sim_time=self.time, reason=reason[:256])
        self.events.append(ev)
        if kind == "rejoined":
            self.rejoins += 1
        return ev


@dataclass
class AnswerState:
    letter: str
    answered_by: str
    time: float
    forced: bool
    confidence: float


def action_duration(start: Pose2D, end: Pose2D, path_length: float, speed: float) -> float:
    turn = abs(wrap_angle(end.yaw - start.yaw))
    return max(MIN_ACTION_S, path_length / speed + turn / TURN_RATE)


class Episode:
    """Questions with their ground truth, the robots' progress and the answers they commit."""

    def __init__(self, questions: list[tuple[GroundedQuestion, str]], starts: dict[str, Pose2D], t_max: float) -> None:
        self.questions = {q.qid: q for q, _ in questions}
        self.truth = {q.qid: letter for q, letter in questions}
        self.robots = {rid: RobotState(rid, pose) for rid, pose in starts.items()}
        self.t_max = t_max
        self.answers: dict[str, AnswerState] = {}

    def record_answers(self, rid: str, answers: tuple[AnswerRecord, ...], t: float) -> list[str]:
        """Commit the owner's answers (first one counts); returns problems to log."""
        problems = []
        for a in answers:
            q = self.questions.get(a.qid)
            if q is None:
                problems.append(f"{rid} answered unknown question {a.qid}")
            elif q.owner != rid:
                problems.append(f"{rid} answered {a.qid}, owned by {q.owner}; ignored")
            elif a.letter not in q.letters:
                problems.append(f"{rid} answered {a.qid} with {a.letter}, not a choice; ignored")
            elif a.qid not in self.answers:
                self.answers[a.qid] = AnswerState(a.letter, a.answered_by, min(t, self.t_max), a.forced, a.confidence)
        return problems

    def committed(self, rid: str) -> tuple[AnswerRecord, ...]:
        """The answers to ``rid``'s own questions committed so far (what a rejoining agent restores)."""
        return tuple(
            AnswerRecord(qid=qid, letter=a.letter, answered_by=a.answered_by, confidence=a.confidence, forced=a.forced)
            for qid, a in self.answers.items()
            if self.questions[qid].owner == rid
        )

    def count_publications(self, rid: str, action: Action) -> None:
        """Add up what ``action`` says ``rid`` published and how messages steered it."""
        robot = self.robots[rid]
        robot.answers_shared += len(action.answer_seqs)
        robot.messages_sent += len(action.message_seqs) - len(action.answer_seqs)
        robot.frontier_with_messages += int(action.frontier_with_messages)
        robot.frontier_changed += int(action.frontier_changed)

    def retire(self, rid: str, lost: bool, coverage: float) -> None:
        """``rid`` stops (or is lost) now, having seen ``coverage`` of its reachable floor."""
        robot = self.robots[rid]
        robot.finished, robot.lost = not lost, lost
        robot.stop_reason = "lost" if lost else self.stop_reason(rid)
        robot.coverage = coverage

    def stop_reason(self, rid: str) -> str:
        """Why ``rid`` stops now: T_max reached, else forced answers to its own questions
        (it gave up: no frontier left), else every own question answered."""
        robot = self.robots[rid]
        if robot.time >= self.t_max:
            return "time_out"
        own = [a for qid, a in self.answers.items() if self.questions[qid].owner == rid]
        return "gave_up" if any(a.forced for a in own) else "answered"

    @property
    def finished(self) -> bool:
        return all(r.finished or r.lost for r in self.robots.values())

    def result(
        self,
        run: str,
        seq: int,
        scene_id: str,
        area: float,
        method: str,
        seed: int,
        wall_time_s: float,
        backend: str,
        team_coverage: float = -1.0,
        precision: MessagePrecision | None = None,
    ) -> EpisodeResult:
        qres = tuple(self._question_result(q) for q in self.questions.values())
        completion = max((r.time for r in self.robots.values()), default=0.0)
        correct = sum(r.correct for r in qres)
        lost = [r.rid for r in self.robots.values() if r.lost]
        note = f"lost robots: {', '.join(lost)}" if lost else ""
        return EpisodeResult(
            run=run,
            sender="sim",
            seq=seq,
            sim_time=completion,
            scene_id=scene_id,
            area_m2=area,
            method=method,
            seed=seed,
            t_max=self.t_max,
            questions=qres,
            robots=tuple(self._robot_result(r) for r in self.robots.values()),
            success_rate=correct / len(qres) if qres else 0.0,
            completion_time=completion,
            ntc=completion / self.t_max,
            wall_time_s=wall_time_s,
            backend=backend,
            note=note,
            team_coverage=team_coverage,
            message_objects=precision.objects if precision else 0,
            message_objects_in_evidence_room=precision.in_evidence_room if precision else 0,
        )

    def _question_result(self, q: GroundedQuestion) -> QuestionResult:
        a = self.answers.get(q.qid)
        truth = self.truth[q.qid]
        return QuestionResult(
            qid=q.qid,
            owner=q.owner,
            qtype=q.qtype,
            correct_letter=truth,
            letter=a.letter if a else "",
            answered_by=a.answered_by if a else "",
            correct=bool(a and a.letter == truth),
            forced=bool(a and a.forced),
            time_answered=a.time if a else -1.0,
        )

    @staticmethod
    def _robot_result(r: RobotState) -> RobotResult:
        return RobotResult(
            rid=r.rid,
            path_length=r.path_length,
            messages_sent=r.messages_sent,
            answers_shared=r.answers_shared,
            steps=r.step,
            finish_time=r.time,
            lost=r.lost,
            rejoins=r.rejoins,
            events=tuple(r.events),
            stop_reason=r.stop_reason,
            coverage=r.coverage,
            frontier_with_messages=r.frontier_with_messages,
            frontier_changed=r.frontier_changed,
        )


def write_result(path: Path, result: EpisodeResult) -> None:
    """The scored episode as JSON (``output.results``); a disk error is a CommCPError naming the path."""
    write_atomic(path, json.dumps(to_json(result), indent=1) + "\n")  # never a 0-byte file


def results_table(result: EpisodeResult) -> str:
    """The result as a plain-text table a person can read."""
    lines = [
        f"episode {result.run}  scene {result.scene_id} ({result.area_m2:.0f} m²)  "
        f"method {result.method}  backend {result.backend}",
        f"{'question':<8} {'owner':<5} {'type':<14} {'answer':<6} {'truth':<5} {'by':<5} {'t (s)':>7} {'ok':<3}",
    ]
    for q in result.questions:
        t = f"{q.time_answered:7.1f}" if q.time_answered >= 0 else "      -"
        mark = "yes" if q.correct else "no"
        letter = (q.letter or "-") + forced_mark(q, result.t_max)
        lines.append(
            f"{q.qid:<8} {q.owner:<5} {q.qtype:<14} {letter:<6} {q.correct_letter:<5} "
            f"{q.answered_by or '-':<5} {t} {mark:<3}"
        )
    for r in result.robots:
        rejoined = f", rejoined {r.rejoins}x" if r.rejoins else ""
        stopped = f" ({r.stop_reason}, {r.coverage:.0%} of its reachable floor seen)" if r.coverage >= 0 else ""
        lines.append(
            f"robot {r.rid}: path {r.path_length:.1f} m, {counted(r.messages_sent, 'message')} sent, "
            f"{counted(r.answers_shared, 'answer')} shared, {counted(r.steps, 'step')}, "
            f"finished at {r.finish_time:.1f} s{stopped}{rejoined}" + (" (LOST)" if r.lost else "")
        )
        for ev in r.events:
            lines.append(f"  {ev.kind:<8} at {ev.sim_time:7.1f} s: {ev.reason}")
    lines.append(
        f"SR {result.success_rate:.2f}  completion {result.completion_time:.1f} s  "
        f"NTC {result.ntc:.2f}  T_max {result.t_max:.0f} s  wall {result.wall_time_s:.1f} s" + forced_legend(result)
    )
    return "\n".join(lines)


def forced_mark(q: QuestionResult, t_max: float) -> str:
    """``*``: an answer forced at T_max; ``+``: forced earlier, when its robot gave up
    exploring (no frontier left); ``""``: not forced."""
    if not q.forced:
        return ""
    return "+" if q.time_answered < t_max - 1e-6 else "*"


def forced_legend(result: EpisodeResult) -> str:
    marks = {forced_mark(q, result.t_max) for q in result.questions} - {""}
    says = {"*": "* forced answer at T_max", "+": "+ forced answer when its robot gave up exploring"}
    return f"   ({'; '.join(says[m] for m in sorted(marks))})" if marks else ""
