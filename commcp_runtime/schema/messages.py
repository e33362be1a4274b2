"""Every payload (docs/architecture.md, "Messages") as a frozen, validated dataclass (**contract**).

Envelope: every :class:`Message` carries ``run``, ``sender``, ``seq`` (per sender, from 0)
and ``sim_time``. Nested records (objects, questions, chat turns...) are :class:`Record`.
Bump a message's ``SCHEMA`` version when its fields change incompatibly. A new field
with a default is compatible (a payload written without it still decodes), so it keeps
the version: ``RobotResult.rejoins`` / ``events`` were added this way.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from commcp_runtime.errors import SchemaError
from commcp_runtime.schema.codec import Message, Record, array, items, json_object, num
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
    """A multiple-choice question with its owner and the structure the oracle needs.

    The correct letter is not here: only the sim host knows it and scores answers.
    """

    qid: str = txt(ident=True)
    owner: str = txt(ident=True)
    qtype: str = txt(16, choices=QUESTION_TYPES)
    text: str = txt(512)
    choices: tuple[str, ...] = items(4, min_items=2, max_len=128)
    target_categories: tuple[str, ...] = items(8, min_items=1, max_len=64)
    evidence_ids: tuple[int, ...] = items(64, lo=1, hi=2**31 - 1)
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
class RobotSpec(Record):
    rid: str = txt(ident=True)
    start: tuple[float, float, float] = num(-BIG, BIG)


@dataclass(frozen=True, kw_only=True)
class TimeModel(Record):
    """The time model (docs/architecture.md): movement at ``speed``; each message costs its sender 1/message_rate s."""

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


@dataclass(frozen=True, kw_only=True)
class RobotResult(Record):
    rid: str = txt(ident=True)
    path_length: float = num(0.0, BIG)
    messages_sent: int = num(0, 2**31)
    steps: int = num(0, 2**31)
    finish_time: float = num(0.0, BIG)
    lost: bool = False
    rejoins: int = dataclasses.field(default=0, metadata={"lo": 0, "hi": 2**31})
    events: tuple[RobotEvent, ...] = items(256, empty=True)


@dataclass(frozen=True, kw_only=True)
class PastView(Record):
    """Where a robot stood for one of its past observations (``step``, at ``sim_time``)."""

    step: int = num(0, 2**31)
    sim_time: float = num(0.0, BIG)
    pose: tuple[float, float, float] = num(-BIG, BIG)


# --- messages ---------------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class EpisodeSpec(Envelope):
    SCHEMA: ClassVar[str] = "commcp.EpisodeSpec/1"
    scene_id: str = txt(128)
    area_m2: float = num(0.0, 1e6)
    bounds: tuple[float, float, float, float] = num(-BIG, BIG)
    rooms: tuple[str, ...] = items(256, max_len=64)
    robots: tuple[RobotSpec, ...] = items(256, min_items=1)
    questions: tuple[QuestionSpec, ...] = items(1024)
    time: TimeModel
    camera: CameraSpec
    seed: int = dataclasses.field(default=0, metadata={"lo": 0, "hi": 2**63})

    def check(self) -> None:
        xmin, ymin, xmax, ymax = self.bounds
        if not (xmin < xmax and ymin < ymax):
            raise SchemaError(f"bounds: need xmin < xmax and ymin < ymax, got {self.bounds}")
        rids = [r.rid for r in self.robots]
        if len(set(rids)) != len(rids):
            raise SchemaError("robots: duplicate robot ids")
        for q in self.questions:
            if q.owner not in rids:
                raise SchemaError(f"questions: {q.qid} owned by unknown robot {q.owner!r}")


@dataclass(frozen=True, kw_only=True)
class Action(Envelope):
    """A robot's step: answers given now, messages it sent, then where to go next."""

    SCHEMA: ClassVar[str] = "commcp.Action/1"
    kind: str = txt(8, choices=("observe", "move", "stop"))
    goal: tuple[float, float] = num(-BIG, BIG)
    goal_yaw: float = num(-10.0, 10.0)
    answers: tuple[AnswerRecord, ...] = items(64)
    message_seqs: tuple[int, ...] = items(256, lo=0, hi=2**53)
    comm_seq: int = num(-1, 2**53)


@dataclass(frozen=True, kw_only=True)
class Observation(Envelope):
    """What the sim returns for a step: frames, pose, time and the message high-water marks."""

    SCHEMA: ClassVar[str] = "commcp.Observation/1"
    robot: str = txt(ident=True)
    step: int = num(0, 2**31)
    pose: tuple[float, float, float] = num(-BIG, BIG)
    rgb: np.ndarray = array("uint8", 3)
    depth: np.ndarray = array("float32", 2)
    instance: np.ndarray = array("int32", 2)
    visible: tuple[ObjectInfo, ...] = items(4096)
    marks: tuple[SenderMark, ...] = items(256)
    path_length: float = num(0.0, BIG)
    blocked: bool = False
    done: bool = False
    reason: str = txt(128)

    def check(self) -> None:
        h, w = self.depth.shape
        if self.rgb.shape != (h, w, 3):
            raise SchemaError(f"rgb: shape {self.rgb.shape} does not match depth {(h, w)} x 3")
        if self.instance.shape != (h, w):
            raise SchemaError(f"instance: shape {self.instance.shape} does not match depth {(h, w)}")


REJOIN_STATES = ("fresh", "rejoin", "finished", "lost")


@dataclass(frozen=True, kw_only=True)
class Rejoin(Envelope):
    """The sim's reply to ``sim/robot/<rid>/rejoin``: what it knows of a robot's progress.

    ``state``: ``fresh`` (no action yet: start from scratch), ``rejoin`` (take over at
    ``next_seq``), ``finished`` or ``lost`` (nothing left to do). ``comm_seq``: the highest
    publication seq the robot's actions have reported; ``publications``: every publication
    of the robot the sim received, seqs 0.. in order, length-prefixed
    (:func:`~commcp_runtime.schema.publications.pack_history`); ``answers``: the answers to
    its own questions the sim has committed; ``views``: the poses of its observations so
    far, the last being the latest one (re-rendered on ``sim/robot/<rid>/view``).
    """

    SCHEMA: ClassVar[str] = "commcp.Rejoin/1"
    robot: str = txt(ident=True)
    state: str = txt(16, choices=REJOIN_STATES)
    next_seq: int = num(0, 2**31)
    comm_seq: int = num(-1, 2**53)
    pose: tuple[float, float, float] = num(-BIG, BIG)
    answers: tuple[AnswerRecord, ...] = items(1024, empty=True)
    views: tuple[PastView, ...] = items(1 << 20, empty=True)
    publications: np.ndarray | None = array("uint8", 1, optional=True)
    reason: str = txt(256)


@dataclass(frozen=True, kw_only=True)
class Request(Envelope):
    SCHEMA: ClassVar[str] = "commcp.Request/1"
    qid: str = txt(ident=True)
    question: str = txt(512)
    target_categories: tuple[str, ...] = items(8, max_len=64)
    withdrawn: bool = False


@dataclass(frozen=True, kw_only=True)
class CalibratedMessage(Envelope):
    SCHEMA: ClassVar[str] = "commcp.Message/1"
    recipient: str = txt(ident=True)
    qid: str = txt(ident=True)
    target: str = txt(128)
    relevant: tuple[SeenObject, ...] = items(256)
    possible_targets: tuple[SeenObject, ...] = items(256)
    position: tuple[float, float] = num(-BIG, BIG)
    text: str = txt(4096)
    filter: str = txt(16, choices=("conformal", "none", "random"))

    def check(self) -> None:
        if not self.relevant and not self.possible_targets:
            raise SchemaError("relevant/possible_targets: a message must carry at least one object")


@dataclass(frozen=True, kw_only=True)
class SharedAnswer(Envelope):
    SCHEMA: ClassVar[str] = "commcp.SharedAnswer/1"
    owner: str = txt(ident=True)
    qid: str = txt(ident=True)
    letter: str = txt(1, choices=LETTERS)
    confidence: float = num(0.0, 1.0)
    probabilities: tuple[float, ...] = items(4, lo=0.0, hi=1.0)
    relevance: float = num(0.0, 1.0)


@dataclass(frozen=True, kw_only=True)
class Status(Envelope):
    SCHEMA: ClassVar[str] = "commcp.Status/1"
    step: int = num(0, 2**31)
    answered: tuple[str, ...] = items(256, max_len=64)
    open: tuple[str, ...] = items(256, max_len=64)
    done: bool = False
    note: str = txt(512)


@dataclass(frozen=True, kw_only=True)
class ChoiceQuery(Envelope):
    SCHEMA: ClassVar[str] = "commcp.ChoiceQuery/1"
    model: str = txt(128)
    messages: tuple[ChatMessage, ...] = items(64, min_items=1)
    options: tuple[str, ...] = items(64, min_items=2, max_len=32)
    image: np.ndarray | None = array("uint8", 3, optional=True)
    context: dict[str, Any] = json_object()
    seed: int = dataclasses.field(default=0, metadata={"lo": 0, "hi": 2**63})


@dataclass(frozen=True, kw_only=True)
class InferenceReply(Envelope):
    """What every worker reply carries besides its answer: who served it, how, how fast."""

    model: str = txt(128)
    backend: str = txt(64)
    oracle: bool = False
    error: str = txt(2048)
    queue_s: float = num(0.0, BIG)
    compute_s: float = num(0.0, BIG)
    batch_size: int = num(0, 1 << 20)
    replica: str = txt(128)


@dataclass(frozen=True, kw_only=True)
class ChoiceReply(InferenceReply):
    SCHEMA: ClassVar[str] = "commcp.ChoiceReply/1"
    options: tuple[str, ...] = items(64, max_len=32)
    probabilities: tuple[float, ...] = items(64, lo=0.0, hi=1.0)

    def check(self) -> None:
        if not self.error and len(self.probabilities) != len(self.options):
            raise SchemaError("probabilities: one per option required")


@dataclass(frozen=True, kw_only=True)
class ChoicePrompt(Record):
    """One prompt of a :class:`ChoiceBatch`; ``with_image`` attaches the batch's image."""

    messages: tuple[ChatMessage, ...] = items(64, min_items=1)
    options: tuple[str, ...] = items(64, min_items=2, max_len=32)
    context: dict[str, Any] = json_object()
    seed: int = dataclasses.field(default=0, metadata={"lo": 0, "hi": 2**63})
    with_image: bool = False


@dataclass(frozen=True, kw_only=True)
class ChoiceBatch(Envelope):
    """Several choice prompts in one query (an agent step's prompts about one view).

    Served on the same ``choice`` keys as :class:`ChoiceQuery`; answered by a
    :class:`ChoiceBatchReply` with one outcome per prompt, in order.
    """

    SCHEMA: ClassVar[str] = "commcp.ChoiceBatch/1"
    model: str = txt(128)
    prompts: tuple[ChoicePrompt, ...] = items(MAX_BATCH_ITEMS, min_items=1)
    image: np.ndarray | None = array("uint8", 3, optional=True)

    def check(self) -> None:
        if self.image is None and any(p.with_image for p in self.prompts):
            raise SchemaError("image: required by a prompt with with_image")


@dataclass(frozen=True, kw_only=True)
class ChoiceOutcome(Record):
    """One prompt's answer: the probabilities of its options, or why it failed."""

    probabilities: tuple[float, ...] = items(64, lo=0.0, hi=1.0)
    error: str = txt(2048)


@dataclass(frozen=True, kw_only=True)
class ChoiceBatchReply(InferenceReply):
    """``error`` fails the whole batch (e.g. ``overload: ...``); a prompt fails in its outcome."""

    SCHEMA: ClassVar[str] = "commcp.ChoiceBatchReply/1"
    outcomes: tuple[ChoiceOutcome, ...] = items(MAX_BATCH_ITEMS, empty=True)


@dataclass(frozen=True, kw_only=True)
class GenerateQuery(Envelope):
    SCHEMA: ClassVar[str] = "commcp.GenerateQuery/1"
    model: str = txt(128)
    messages: tuple[ChatMessage, ...] = items(64, min_items=1)
    max_new_tokens: int = num(1, 4096)
    temperature: float = num(0.0, 10.0)
    image: np.ndarray | None = array("uint8", 3, optional=True)
    context: dict[str, Any] = json_object()
    seed: int = dataclasses.field(default=0, metadata={"lo": 0, "hi": 2**63})


@dataclass(frozen=True, kw_only=True)
class GenerateReply(InferenceReply):
    SCHEMA: ClassVar[str] = "commcp.GenerateReply/1"
    text: str = txt(MAX_PROMPT)


@dataclass(frozen=True, kw_only=True)
class EpisodeResult(Envelope):
    SCHEMA: ClassVar[str] = "commcp.EpisodeResult/1"
    scene_id: str = txt(128)
    area_m2: float = num(0.0, 1e6)
    method: str = txt(32)
    seed: int = dataclasses.field(default=0, metadata={"lo": 0, "hi": 2**63})
    t_max: float = num(1e-3, BIG)
    questions: tuple[QuestionResult, ...] = items(1024)
    robots: tuple[RobotResult, ...] = items(256)
    success_rate: float = num(0.0, 1.0)
    completion_time: float = num(0.0, BIG)
    ntc: float = num(0.0, BIG)
    wall_time_s: float = num(0.0, BIG)
    backend: str = txt(128)
    note: str = txt(1024)
