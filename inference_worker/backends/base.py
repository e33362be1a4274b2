"""What every inference backend provides, the plain-Python items it consumes, and a registry.

A backend answers two kinds of query, always in batches (a batch of one is fine):

- ``choice_batch``: for each item, the probability of each option's first token after the
  chat prompt, softmax-normalised over the options (EUC / KnowNo style);
- ``generate_batch``: for each item, generated text.

Items are frozen dataclasses of plain Python (plus an optional numpy image) so the
batcher, the oracle and the Zenoh server can share them without importing torch.

Backends register themselves by name with :func:`register_backend`; :func:`create_backend`
imports a built-in backend's module only when it is asked for, so the oracle never pulls
in torch.
"""

from __future__ import annotations

import importlib
import inspect
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol, TypeVar, runtime_checkable

import numpy as np

from commcp_runtime.config.variants import ModelConfig
from commcp_runtime.errors import CommCPError

ROLES = frozenset({"system", "user", "assistant"})

Message = tuple[str, str]  # (role, content)


@dataclass(frozen=True)
class ChoiceItem:
    """One option-probability query."""

    messages: tuple[Message, ...]
    options: tuple[str, ...]
    image: np.ndarray | None = None
    context: dict[str, Any] = field(default_factory=dict)
    seed: int = 0


@dataclass(frozen=True)
class GenerateItem:
    """One text-generation query; ``temperature == 0`` means greedy decoding."""

    messages: tuple[Message, ...]
    max_new_tokens: int = 64
    temperature: float = 0.0
    image: np.ndarray | None = None
    context: dict[str, Any] = field(default_factory=dict)
    seed: int = 0


@runtime_checkable
class Backend(Protocol):
    """An LLM / VLM (real or simulated) that serves batches of queries."""

    name: str
    is_oracle: bool

    def choice_batch(self, items: list[ChoiceItem]) -> list[list[float]]:
        """Per item, one probability per option (summing to 1), in option order."""
        ...

    def generate_batch(self, items: list[GenerateItem]) -> list[str]:
        """Per item, the generated text (without the prompt)."""
        ...


def validate_messages(messages: tuple[Message, ...]) -> None:
    """Raise CommCPError unless ``messages`` is a non-empty tuple of (role, text) pairs."""
    if not messages:
        raise CommCPError("a query needs at least one chat message")
    for i, msg in enumerate(messages):
        if len(msg) != 2 or not all(isinstance(part, str) for part in msg):
            raise CommCPError(f"message {i} must be a (role, content) pair of strings")
        if msg[0] not in ROLES:
            raise CommCPError(f"message {i} has role {msg[0]!r}; expected one of {sorted(ROLES)}")


def validate_choice_item(item: ChoiceItem) -> None:
    """Checks common to every backend: messages, options non-empty, distinct, non-blank."""
    validate_messages(item.messages)
    if len(item.options) < 2:
        raise CommCPError(f"a choice query needs at least two options, got {list(item.options)}")
    if any(not isinstance(o, str) or not o.strip() for o in item.options):
        raise CommCPError(f"options must be non-blank strings, got {list(item.options)}")
    if len(set(item.options)) != len(item.options):
        raise CommCPError(f"options must be distinct, got {list(item.options)}")


def validate_generate_item(item: GenerateItem) -> None:
    """Checks common to every backend: messages, token budget, temperature."""
    validate_messages(item.messages)
    if not 1 <= item.max_new_tokens <= 4096:
        raise CommCPError(f"max_new_tokens must be in 1..4096, got {item.max_new_tokens}")
    if not 0.0 <= item.temperature <= 10.0:
        raise CommCPError(f"temperature must be in [0, 10], got {item.temperature}")


BackendFactory = Callable[..., Backend]
F = TypeVar("F", bound=BackendFactory)

_REGISTRY: dict[str, BackendFactory] = {}

# Built-in backends, imported on first use (the transformers one imports torch).
_BUILTIN_MODULES: dict[str, str] = {
    "oracle": "inference_worker.backends.oracle",
    "transformers": "inference_worker.backends.transformers_backend",
    "vllm": "inference_worker.backends.vllm_backend",  # imports vllm only when built
}


def register_backend(name: str, config: type[ModelConfig] | None = None) -> Callable[[F], F]:
    """Class / factory decorator: make ``create_backend(name, ...)`` build it. ``config``:
    the :class:`~commcp_runtime.config.variants.ModelConfig` kind holding the backend's own
    keys, registered here as ``models.<role>.backend = name`` (None: one registered
    already, as the built-in backends' are in the core); its ``backend_options()`` are the
    keyword options the worker builds the backend with."""
    if config is not None:
        ModelConfig.variants.register(name)(config)

    def decorate(factory: F) -> F:
        if name in _REGISTRY and _REGISTRY[name] is not factory:
            raise CommCPError(f"backend {name!r} is registered twice")
        _REGISTRY[name] = factory
        return factory

    return decorate


def available_backends() -> list[str]:
    """Names :func:`create_backend` accepts (registered or built in)."""
    return sorted(set(_REGISTRY) | set(_BUILTIN_MODULES))


def create_backend(backend: str, /, **options: Any) -> Backend:
    """Build the backend registered as ``backend`` with its keyword options (``name`` is one)."""
    if backend not in _REGISTRY and backend in _BUILTIN_MODULES:
        importlib.import_module(_BUILTIN_MODULES[backend])
    factory = _REGISTRY.get(backend)
    if factory is None:
        raise CommCPError(f"unknown backend {backend!r}; available: {available_backends()}")
    try:
        inspect.signature(factory).bind(**options)
    except TypeError as exc:
        raise CommCPError(f"bad options for backend {backend!r}: {exc}") from exc
    return factory(**options)
