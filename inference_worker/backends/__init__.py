"""Inference backends: the protocol, the registry, and the built-in implementations."""

from inference_worker.backends.base import (
    Backend,
    ChoiceItem,
    GenerateItem,
    available_backends,
    create_backend,
    register_backend,
)

__all__ = [
    "Backend",
    "ChoiceItem",
    "GenerateItem",
    "available_backends",
    "create_backend",
    "register_backend",
]
