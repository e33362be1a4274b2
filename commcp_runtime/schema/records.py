"""The envelope every message carries and the records messages nest (objects, questions,
chat turns, results...), with the vocabularies they share (**contract**).

Envelope: every :class:`~commcp_runtime.schema.codec.Message` carries ``run``, ``sender``,
``seq`` (per sender, from 0) and ``sim_time``, but those of :mod:`~commcp_runtime.schema.transport`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import ClassVar

from commcp_runtime.errors import SchemaError
from commcp_runtime.schema.codec import Message, Record, items, num
from commcp_runtime.schema.codec import text as txt

QUESTION_TYPES = ("location", "identification", "counting", "existence", "state")
ATTRIBUTES = ("room", "colour", "count", "exists", "state")
LETTERS = ("A", "B", "C", "D")
METHODS = ("commcp", "no-cp", "com-control", "no-answer-sharing", "mmeuc", "mmfbe")
MAX_PROMPT = 32_768
BIG = 1e9
MAX_BATCH_ITEMS = 256


@dataclass(frozen=True, kw_only=True)
class Envelope(Message):
    run: str = txt(ident=True)
    sender: str = txt(ident=True)
    seq: int = num(0, 2**53)
    sim_time: float = num(0.0, BIG)


@dataclass(frozen=True, kw_only=True)
class ErrorReply(Message):
    """A queryable's error reply: the type of the handler's error (``kind``) and its message.
    A receiver branches on ``kind`` (:class:`~commcp_runtime.errors.RemoteError`), never on
    ``message``, which is for a person."""

    SCHEMA: ClassVar[str] = "commcp.ErrorReply/1"
    kind: str = txt(64)
    message: str = txt(4096)


# --- nested records ---------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class ObjectInfo(Record):
    """One object as the semantic sensor reports it (ground truth of a sighting)."""

    instance_id: int = num(1, 2**31 - 1)
    category: str = txt(64)
    colour: str = txt(32)
    position: tuple[float, float, float] = num(-BIG, BIG)
    room: str = txt(64)
    state: str = txt(16, choices=("", "on", "off", "open", "closed"))
    pixels: int = num(0, 2**31 - 1)


@dataclass(frozen=True, kw_only=True)
class QuestionSpec(Record):
    """A multiple-choice question as every agent reads it: its wording, choices, type and
    owner, and the words of the wording (target categories, attribute, room).

    Nothing here needs the ground truth: the correct letter and the evidence instances
    are in :class:`GroundedQuestion`, which only the sim host holds.
    """

    qid: str = txt(ident=True)
    owner: str = txt(ident=True)
    qtype: str = txt(16, choices=QUESTION_TYPES)
    text: str = txt(512)
    choices: tuple[str, ...] = items(4, min_items=2, max_len=128)
    target_categories: tuple[str, ...] = items(8, min_items=1, max_len=64)
    attribute: str = txt(16, choices=ATTRIBUTES)
    room: str = txt(64)

    def check(self) -> None:
        if len(self.choices) not in (2, 4):
            raise SchemaError(f"choices: need 2 or 4 choices, got {len(self.choices)}")
        if len(set(c.lower() for c in self.choices)) != len(self.choices):
            raise SchemaError("choices: duplicates")

    @property
    def letters(self) -> tuple[str, ...]:
        return LETTERS[: len(self.choices)]


@dataclass(frozen=True, kw_only=True)
class GroundedQuestion(QuestionSpec):
    """A question with its ground-truth evidence instances: the sim host's and the
    dataset's form, never sent to an agent (:meth:`public` is what an agent gets)."""

    evidence_ids: tuple[int, ...] = items(64, lo=1, hi=2**31 - 1)

    def public(self) -> QuestionSpec:
        """The question as an agent may read it: without the evidence."""
        shown = {f.name: getattr(self, f.name) for f in dataclasses.fields(QuestionSpec)}
        return QuestionSpec(**shown)


@dataclass(frozen=True, kw_only=True)
class RoomObjects(Record):
    """One room of a scene and the instance ids of every object in it (the answer key)."""

    room: str = txt(64)
    objects: tuple[int, ...] = items(4096, empty=True, lo=1, hi=2**31 - 1)


@dataclass(frozen=True, kw_only=True)
class RobotSpec(Record):
    rid: str = txt(ident=True)
    start: tuple[float, float, float] = num(-BIG, BIG)


@dataclass(frozen=True, kw_only=True)
class TimeModel(Record):
    """The time model (docs/architecture.md, Time): movement at ``speed``; each message
    costs its sender 1/message_rate s."""

    mode: str = txt(16, choices=("sim", "realtime"))
    speed: float = num(1e-3, 100.0)
    message_rate: float = num(1e-3, 1000.0)
    t_max: float = num(1e-3, BIG)
    step_length: float = num(0.05, 100.0)


@dataclass(frozen=True, kw_only=True)
class CameraSpec(Record):
    width: int = num(8, 8192)
    height: int = num(8, 8192)
    hfov_deg: float = num(1.0, 179.0)
    height_m: float = num(0.0, 10.0)
    tilt_deg: float = num(-90.0, 90.0)
    max_depth_m: float = num(0.1, 1000.0)


@dataclass(frozen=True, kw_only=True)
class SenderMark(Record):
    """The highest ``seq`` of ``sender`` that must be visible at an observation's time."""

    sender: str = txt(ident=True)
    seq: int = num(-1, 2**53)


@dataclass(frozen=True, kw_only=True)
class AnswerRecord(Record):
    """An answer a robot commits to, sent with its action so the sim can score it."""

    qid: str = txt(ident=True)
    letter: str = txt(1, choices=LETTERS)
    answered_by: str = txt(ident=True)
    confidence: float = num(0.0, 1.0)
    forced: bool = False


@dataclass(frozen=True, kw_only=True)
class ChatMessage(Record):
    role: str = txt(16, choices=("system", "user", "assistant"))
    content: str = txt(MAX_PROMPT)


@dataclass(frozen=True, kw_only=True)
class SeenObject(Record):
    """An object in a calibrated message, with the LLM's option probability."""

    category: str = txt(64)
    colour: str = txt(32)
    position: tuple[float, float] = num(-BIG, BIG)
    probability: float = num(0.0, 1.0)
    instance_id: int = num(0, 2**31 - 1)


@dataclass(frozen=True, kw_only=True)
class QuestionResult(Record):
    qid: str = txt(ident=True)
    owner: str = txt(ident=True)
    qtype: str = txt(16, choices=QUESTION_TYPES)
    correct_letter: str = txt(1, choices=LETTERS)
    letter: str = txt(1, choices=("", *LETTERS))
    answered_by: str = txt(64)
    correct: bool = False
    forced: bool = False
    time_answered: float = num(-1.0, BIG)


ROBOT_EVENTS = ("vanished", "rejoined", "lost")


@dataclass(frozen=True, kw_only=True)
class RobotEvent(Record):
    """A fault in a robot's episode: its process ``vanished`` (liveliness token gone), it
    ``rejoined`` (a restarted agent took over its place) or it was retired as ``lost``.
    ``sim_time`` is the robot's simulated time then; ``reason`` says what happened in
    wall-clock terms (these are the episode's only wall-clock-driven facts)."""

    kind: str = txt(16, choices=ROBOT_EVENTS)
    sim_time: float = num(-1.0, BIG)
    reason: str = txt(256)


STOP_REASONS = ("", "answered", "gave_up", "time_out", "lost")


@dataclass(frozen=True, kw_only=True)
class RobotResult(Record):
    rid: str = txt(ident=True)
    path_length: float = num(0.0, BIG)
    messages_sent: int = num(0, 2**31)  # calibrated messages (charged), shared answers not included
    answers_shared: int = dataclasses.field(default=0, metadata={"lo": 0, "hi": 2**31})  # charged too
    steps: int = num(0, 2**31)
    finish_time: float = num(0.0, BIG)
    lost: bool = False
    rejoins: int = dataclasses.field(default=0, metadata={"lo": 0, "hi": 2**31})
    events: tuple[RobotEvent, ...] = items(256, empty=True)
    # Why it stopped exploring (at ``finish_time``): "answered" (every own question),
    # "gave_up" (no frontier left: forced answers before T_max), "time_out" (T_max) or
    # "lost"; "" in records from before it was recorded.
    stop_reason: str = dataclasses.field(default="", metadata={"max_len": 16, "choices": STOP_REASONS})
    # The share of its reachable floor its frames had seen when it stopped (sim_host.coverage);
    # -1 where not recorded.
    coverage: float = dataclasses.field(default=-1.0, metadata={"lo": -1.0, "hi": 1.0, "finite": True})
    # Frontier choices made on a value map holding partners' messages, and those of them
    # where the same draw without the messages chose another frontier.
    frontier_with_messages: int = dataclasses.field(default=0, metadata={"lo": 0, "hi": 2**31})
    frontier_changed: int = dataclasses.field(default=0, metadata={"lo": 0, "hi": 2**31})


@dataclass(frozen=True, kw_only=True)
class PastView(Record):
    """Where a robot stood for one of its past observations (``step``, at ``sim_time``)."""

    step: int = num(0, 2**31)
    sim_time: float = num(0.0, BIG)
    pose: tuple[float, float, float] = num(-BIG, BIG)
