"""The inference workers' queries and replies (**contract**): choice prompts, one at a time
or batched over one view, and free generation; every reply says who served it and how fast."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from commcp_runtime.errors import SchemaError
from commcp_runtime.schema.codec import Record, array, items, json_object, num
from commcp_runtime.schema.codec import text as txt
from commcp_runtime.schema.records import BIG, MAX_BATCH_ITEMS, MAX_PROMPT, ChatMessage, Envelope

ERROR_KINDS = ("", "overloaded", "failed")
"""A reply's ``error_kind``: "" (answered), "overloaded" (the replica's queue is full: ask
another or later) or "failed" (the query itself failed: asking again will not help)."""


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
    error_kind: str = txt(16, choices=ERROR_KINDS, default="")  # a new field with a default: same version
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
    """``error`` fails the whole batch (``error_kind`` says how); a prompt fails in its outcome."""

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
class GeneratePrompt(Record):
    """One prompt of a :class:`GenerateBatch`; ``with_image`` attaches the batch's image."""

    messages: tuple[ChatMessage, ...] = items(64, min_items=1)
    max_new_tokens: int = num(1, 4096)
    temperature: float = num(0.0, 10.0)
    context: dict[str, Any] = json_object()
    seed: int = dataclasses.field(default=0, metadata={"lo": 0, "hi": 2**63})
    with_image: bool = False


@dataclass(frozen=True, kw_only=True)
class GenerateBatch(Envelope):
    """Several generation prompts in one query (an agent step's relevance analyses).

    Served on ``generate-batch``; answered by a :class:`GenerateBatchReply` with one
    outcome per prompt, in order. Each prompt is generated as if asked alone (its own seed).
    """

    SCHEMA: ClassVar[str] = "commcp.GenerateBatch/1"
    model: str = txt(128)
    prompts: tuple[GeneratePrompt, ...] = items(MAX_BATCH_ITEMS, min_items=1)
    image: np.ndarray | None = array("uint8", 3, optional=True)

    def check(self) -> None:
        if self.image is None and any(p.with_image for p in self.prompts):
            raise SchemaError("image: required by a prompt with with_image")


@dataclass(frozen=True, kw_only=True)
class GenerateOutcome(Record):
    """One prompt's generated text, or why it failed."""

    text: str = txt(MAX_PROMPT)
    error: str = txt(2048)


@dataclass(frozen=True, kw_only=True)
class GenerateBatchReply(InferenceReply):
    """``error`` fails the whole batch (``error_kind`` says how); a prompt fails in its outcome."""

    SCHEMA: ClassVar[str] = "commcp.GenerateBatchReply/1"
    outcomes: tuple[GenerateOutcome, ...] = items(MAX_BATCH_ITEMS, empty=True)
