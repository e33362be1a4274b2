"""Stand-ins for the inference client (:class:`commcp_runtime.inference.InferenceClient`),
for tests of what the agents ask and do with the answers, with no worker behind them."""

from __future__ import annotations

from dataclasses import dataclass, field
from types import SimpleNamespace
from typing import Any

from commcp_runtime.schema import ChatMessage


def choice_result(probabilities: dict[str, float]) -> Any:
    """What a choice query returns, as far as the agents read it."""
    return SimpleNamespace(probabilities=probabilities)


def generate_result(text: str) -> Any:
    """What a generate query returns, as far as the agents read it."""
    return SimpleNamespace(text=text)


@dataclass
class RecordingClient:
    """Answers every choice uniformly and every generation with "an analysis"; keeps each
    query's messages (``asked``), every message's text (``prompts``) and each context."""

    prompts: list[str] = field(default_factory=list)
    contexts: list[dict[str, Any]] = field(default_factory=list)
    asked: list[tuple[ChatMessage, ...]] = field(default_factory=list)

    def _keep(self, messages: tuple[ChatMessage, ...], context: dict[str, Any] | None) -> None:
        self.prompts += [m.content for m in messages]
        self.contexts.append(context or {})
        self.asked.append(messages)

    async def choice(
        self,
        messages: tuple[ChatMessage, ...],
        options: tuple[str, ...],
        context: dict[str, Any] | None = None,
        **_: Any,
    ) -> Any:
        self._keep(messages, context)
        return choice_result({o: 1.0 / len(options) for o in options})

    async def generate(self, messages: tuple[ChatMessage, ...], context: dict[str, Any] | None = None, **_: Any) -> Any:
        self._keep(messages, context)
        return generate_result("an analysis")
