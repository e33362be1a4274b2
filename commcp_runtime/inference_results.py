"""What an inference query returns to the agent (:mod:`commcp_runtime.inference`)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class ChoiceResult:
    probabilities: dict[str, float]
    model: str
    backend: str
    oracle: bool
    compute_s: float
    queue_s: float = 0.0
    batch_size: int = 1


@dataclass(frozen=True)
class GenerateResult:
    text: str
    model: str
    backend: str
    oracle: bool
    compute_s: float
