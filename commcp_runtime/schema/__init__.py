"""Message schemas (DESIGN §3): frozen dataclasses with validated binary encoding."""

from commcp_runtime.schema.codec import Message, Record
from commcp_runtime.schema.messages import (
    ATTRIBUTES,
    LETTERS,
    METHODS,
    QUESTION_TYPES,
    Action,
    AnswerRecord,
    CalibratedMessage,
    CameraSpec,
    ChatMessage,
    ChoiceBatch,
    ChoiceBatchReply,
    ChoiceOutcome,
    ChoicePrompt,
    ChoiceQuery,
    ChoiceReply,
    Envelope,
    EpisodeResult,
    EpisodeSpec,
    GenerateQuery,
    GenerateReply,
    ObjectInfo,
    Observation,
    PastView,
    QuestionResult,
    QuestionSpec,
    Rejoin,
    Request,
    RobotEvent,
    RobotResult,
    RobotSpec,
    SeenObject,
    SenderMark,
    SharedAnswer,
    Status,
    TimeModel,
)

MESSAGE_TYPES: tuple[type[Message], ...] = (
    EpisodeSpec, Action, Observation, Request, CalibratedMessage, SharedAnswer, Status,
    ChoiceQuery, ChoiceReply, ChoiceBatch, ChoiceBatchReply, GenerateQuery, GenerateReply, EpisodeResult,
    Rejoin,
)
BY_SCHEMA: dict[str, type[Message]] = {cls.SCHEMA: cls for cls in MESSAGE_TYPES}

__all__ = [
    "ATTRIBUTES", "BY_SCHEMA", "LETTERS", "MESSAGE_TYPES", "METHODS", "QUESTION_TYPES",
    "Action", "AnswerRecord", "CalibratedMessage", "CameraSpec", "ChatMessage", "ChoiceBatch", "ChoiceBatchReply",
    "ChoiceOutcome", "ChoicePrompt", "ChoiceQuery",
    "ChoiceReply", "Envelope", "EpisodeResult", "EpisodeSpec", "GenerateQuery", "GenerateReply",
    "Message", "ObjectInfo", "Observation", "PastView", "QuestionResult", "QuestionSpec", "Record", "Rejoin",
    "Request", "RobotEvent", "RobotResult", "RobotSpec", "SeenObject", "SenderMark", "SharedAnswer", "Status",
    "TimeModel",
]
