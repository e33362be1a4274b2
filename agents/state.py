"""What one robot knows about the questions: its own, its partners', and the answers."""

from __future__ import annotations

from dataclasses import dataclass, field

from agents.communication import PartnerRequest
from agents.confidence import QuestionTracker
from commcp_runtime.schema import AnswerRecord, EpisodeSpec, ObjectInfo, QuestionSpec, Request


@dataclass
class Accepted:
    letter: str
    by: str
    confidence: float
    forced: bool = False
    sim_time: float = 0.0


@dataclass
class QuestionBook:
    me: str
    questions: dict[str, QuestionSpec]
    trackers: dict[str, QuestionTracker] = field(default_factory=dict)
    accepted: dict[str, Accepted] = field(default_factory=dict)
    uncommitted: list[str] = field(default_factory=list)
    requests: dict[str, PartnerRequest] = field(default_factory=dict)
    shared: set[str] = field(default_factory=set)

    @classmethod
    def from_episode(cls, spec: EpisodeSpec, me: str) -> QuestionBook:
        return cls(me=me, questions={q.qid: q for q in spec.questions})

    def own(self) -> list[QuestionSpec]:
        return [q for q in self.questions.values() if q.owner == self.me]

    def own_open(self) -> list[QuestionSpec]:
        return [q for q in self.own() if q.qid not in self.accepted]

    def partner_open(self) -> list[QuestionSpec]:
        """Partners' questions with an open help request that this robot has not answered."""
        return [self.questions[qid] for qid in self.requests if qid not in self.shared]

    def tracker(self, qid: str) -> QuestionTracker:
        return self.trackers.setdefault(qid, QuestionTracker())

    def accept(self, qid: str, answer: Accepted) -> bool:
        if qid in self.accepted:
            return False
        self.accepted[qid] = answer
        self.uncommitted.append(qid)
        return True

    def on_request(self, req: Request) -> None:
        if req.withdrawn:
            self.requests.pop(req.qid, None)
        elif req.qid in self.questions and self.questions[req.qid].owner == req.sender:
            self.requests[req.qid] = PartnerRequest(req.sender, req.qid, req.question, req.target_categories)

    def commit(self) -> tuple[AnswerRecord, ...]:
        """Answers accepted since the last action, for the sim to score."""
        out = tuple(
            AnswerRecord(qid=qid, letter=a.letter, answered_by=a.by, confidence=round(a.confidence, 6), forced=a.forced)
            for qid in self.uncommitted
            for a in [self.accepted[qid]]
        )
        self.uncommitted.clear()
        return out

    def force_open(self, t: float) -> list[str]:
        """At T_max: every open own question gets its best letter so far (EUC's rule)."""
        forced = []
        for q in self.own_open():
            tracker = self.tracker(q.qid)
            letter = tracker.best_letter or q.letters[0]
            self.accept(q.qid, Accepted(letter, self.me, max(tracker.best_score, 0.0), True, t))
            forced.append(q.qid)
        return forced


@dataclass
class Detections:
    """Every object instance the robot has detected, as its best sighting (most pixels).

    What a robot with a map knows: counting and existence questions are answered from the
    instances detected so far, not from one frame."""

    best: dict[int, ObjectInfo] = field(default_factory=dict)

    def add(self, sightings: list[ObjectInfo]) -> None:
        for obj in sightings:
            known = self.best.get(obj.instance_id)
            if known is None or obj.pixels > known.pixels:
                self.best[obj.instance_id] = obj

    def for_question(self, q: QuestionSpec) -> tuple[ObjectInfo, ...]:
        """The detections a counting or existence question's prompts are about: the robot's
        sightings of its target categories and of every object in its room, both read from
        the question's wording (the model reads only these; sending them all would only cost
        bytes). Nothing here needs the ground truth."""
        if q.qtype not in ("counting", "existence"):
            return ()
        targets, room = {t.lower() for t in q.target_categories}, q.room.lower()
        return tuple(
            o
            for _, o in sorted(self.best.items())
            if o.category.lower() in targets or (room and o.room.lower() == room)
        )
