"""Every payload as a frozen, validated dataclass (**contract**).

Envelope: every :class:`Message` carries ``run``, ``sender``, ``seq`` (per sender, from 0)
and ``sim_time``, but the runtime's own queries, history replies and publication metas
(:mod:`~commcp_runtime.schema.transport`), whose key says whose they are. Nested records
(objects, questions, chat turns...) are :class:`Record`. Bump a message's ``SCHEMA``
version when its fields change incompatibly. A new field with a default is compatible (a
payload written without it still decodes), so it keeps the version:
``RobotResult.rejoins`` / ``events`` were added this way.

This module holds the episode's messages (the sim host's and the robots'); the envelope
and the nested records are in :mod:`~commcp_runtime.schema.records`, the inference
workers' queries and replies in :mod:`~commcp_runtime.schema.inference`: all importable
from here. Every message, the runtime's own in :mod:`~commcp_runtime.schema.transport` too,
is importable from :mod:`commcp_runtime.schema`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import ClassVar, Literal, get_args

import numpy as np

from commcp_runtime.errors import SchemaError
from commcp_runtime.schema.codec import Message, Record, array, items, num
from commcp_runtime.schema.codec import text as txt
from commcp_runtime.schema.inference import (
    ChoiceBatch,
    ChoiceBatchReply,
    ChoiceOutcome,
    ChoicePrompt,
    ChoiceQuery,
    ChoiceReply,
    GenerateBatch,
    GenerateBatchReply,
    GenerateOutcome,
    GeneratePrompt,
    GenerateQuery,
    GenerateReply,
    InferenceReply,
)
from commcp_runtime.schema.records import (
    ATTRIBUTES,
    BIG,
    LETTERS,
    MAX_BATCH_ITEMS,
    MAX_PROMPT,
    METHODS,
    QUESTION_TYPES,
    ROBOT_EVENTS,
    AnswerRecord,
    CameraSpec,
    ChatMessage,
    Envelope,
    GroundedQuestion,
    ObjectInfo,
    PastView,
    QuestionResult,
    QuestionSpec,
    RobotEvent,
    RobotResult,
    RobotSpec,
    RoomObjects,
    SeenObject,
    SenderMark,
    TimeModel,
)
from commcp_runtime.schema.transport import check_packed, unpacked


@dataclass(frozen=True, kw_only=True)
class EpisodeSpec(Envelope):
    SCHEMA: ClassVar[str] = "commcp.EpisodeSpec/2"  # /2: questions without evidence_ids (issue 28)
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
    # Which of ``message_seqs`` are shared answers (charged like messages, counted apart).
    answer_seqs: tuple[int, ...] = items(256, lo=0, hi=2**53, empty=True)
    # The frontier this step chose was chosen on a value map holding partners' messages,
    # and whether the same draw without them chose another one (counted into RobotResult).
    frontier_with_messages: bool = False
    frontier_changed: bool = False
    # Whether the next observation carries the RGB and instance images (only perception by
    # a VLM, an image sent to a model and Rerun read them; depth and the visible list always come).
    images: bool = True

    def check(self) -> None:
        if not set(self.answer_seqs) <= set(self.message_seqs):
            raise SchemaError("answer_seqs: every shared answer's seq must be one of message_seqs")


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
        if self.rgb.size == 0 and self.instance.size == 0:
            return  # the images were not asked for (Action.images)
        if self.rgb.shape != (h, w, 3):
            raise SchemaError(f"rgb: shape {self.rgb.shape} does not match depth {(h, w)} x 3")
        if self.instance.shape != (h, w):
            raise SchemaError(f"instance: shape {self.instance.shape} does not match depth {(h, w)}")

    def without_images(self) -> Observation:
        """The observation without its RGB and instance images (``Action.images`` false)."""
        return dataclasses.replace(self, rgb=np.zeros((0, 0, 3), np.uint8), instance=np.zeros((0, 0), np.int32))


RejoinState = Literal["fresh", "rejoin", "finished", "lost"]
REJOIN_STATES: tuple[str, ...] = get_args(RejoinState)


@dataclass(frozen=True, kw_only=True)
class Rejoin(Envelope):
    """The sim's reply to ``sim/robot/<rid>/rejoin``: what it knows of a robot's progress.

    ``state``: ``fresh`` (no action yet: start from scratch), ``rejoin`` (take over at
    ``next_seq``), ``finished`` or ``lost`` (nothing left to do). ``comm_seq``: the highest
    publication seq the robot's actions have reported; ``publications``: every publication
    of the robot the sim received, seqs 0.. in order, back to back, ``publication_sizes``
    their lengths (:meth:`own_publications`); ``answers``: the answers to its own questions
    the sim has committed; ``views``: the poses of its observations so far, the last being
    the latest one (re-rendered on ``sim/robot/<rid>/view``).
    """

    SCHEMA: ClassVar[str] = "commcp.Rejoin/2"  # /2: publications back to back and their sizes (issue 33)
    robot: str = txt(ident=True)
    state: str = txt(16, choices=REJOIN_STATES)
    next_seq: int = num(0, 2**31)
    comm_seq: int = num(-1, 2**53)
    pose: tuple[float, float, float] = num(-BIG, BIG)
    answers: tuple[AnswerRecord, ...] = items(1024, empty=True)
    views: tuple[PastView, ...] = items(1 << 20, empty=True)
    publications: np.ndarray | None = array("uint8", 1, optional=True)
    publication_sizes: np.ndarray | None = array("uint32", 1, optional=True)
    reason: str = txt(256)

    def check(self) -> None:
        if (self.publications is None) != (self.publication_sizes is None):
            raise SchemaError("publication_sizes: needed with publications, and only with them")
        if self.publications is not None and self.publication_sizes is not None:
            check_packed(self.publications, self.publication_sizes, "publication_sizes")

    def own_publications(self) -> list[bytes]:
        """The robot's publications the sim received, in seq order."""
        if self.publications is None or self.publication_sizes is None:
            return []
        return unpacked(self.publications, self.publication_sizes)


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
class AnswerKey(Envelope):
    """What the stand-in worker may know of a run's scene and no agent may read, served by
    the sim host on ``sim/answer-key`` (the access control gives that key to the worker
    alone): every room and the objects in it."""

    SCHEMA: ClassVar[str] = "commcp.AnswerKey/1"
    scene_id: str = txt(128)
    rooms: tuple[RoomObjects, ...] = items(256)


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
    # The share of the robots' reachable floor (union) any of them had seen by the end
    # (sim_host.coverage); -1 where not recorded.
    team_coverage: float = dataclasses.field(default=-1.0, metadata={"lo": -1.0, "hi": 1.0, "finite": True})
    # Objects the episode's messages kept, and those standing in a room that holds their
    # question's evidence (the sim's answer key; sim_host.message_precision).
    message_objects: int = dataclasses.field(default=0, metadata={"lo": 0, "hi": 2**31})
    message_objects_in_evidence_room: int = dataclasses.field(default=0, metadata={"lo": 0, "hi": 2**31})


__all__ = [
    "ATTRIBUTES",
    "BIG",
    "LETTERS",
    "MAX_BATCH_ITEMS",
    "MAX_PROMPT",
    "METHODS",
    "QUESTION_TYPES",
    "REJOIN_STATES",
    "ROBOT_EVENTS",
    "Action",
    "AnswerKey",
    "AnswerRecord",
    "CalibratedMessage",
    "CameraSpec",
    "ChatMessage",
    "ChoiceBatch",
    "ChoiceBatchReply",
    "ChoiceOutcome",
    "ChoicePrompt",
    "ChoiceQuery",
    "ChoiceReply",
    "Envelope",
    "EpisodeResult",
    "EpisodeSpec",
    "GenerateBatch",
    "GenerateBatchReply",
    "GenerateOutcome",
    "GeneratePrompt",
    "GenerateQuery",
    "GenerateReply",
    "GroundedQuestion",
    "InferenceReply",
    "Message",
    "ObjectInfo",
    "Observation",
    "PastView",
    "QuestionResult",
    "QuestionSpec",
    "Record",
    "Rejoin",
    "Request",
    "RobotEvent",
    "RobotResult",
    "RobotSpec",
    "RoomObjects",
    "SeenObject",
    "SenderMark",
    "SharedAnswer",
    "Status",
    "TimeModel",
]
