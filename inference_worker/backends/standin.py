"""The simulated model behind the oracle backend: a noisy observer of the evidence in view.

Model (signal detection, "Thurstonian")
---------------------------------------
For a query with ``n`` options, true option ``t`` (or none) and evidence quality
``q`` in [0, 1], the simulated model holds internal evidence per option

    z_i = signal · q · [i = t] + bias · [i = c] + e_i,      e_i ~ N(0, 1)

where ``c`` is the query's systematic confuser (a neighbouring colour, the count one
below, "yes" for existence, "relevant" for an unrelated object...) and ``e`` is drawn
from a generator seeded by the *content* of the query (the question and the instances
its evidence consists of), never by the step, the robot or the run's seed: the same
evidence gives the same belief on every revisit, for every robot, like a model decoding
greedily. It reports

    p = softmax(overconfidence · signal · q · z).

With ``bias = 0`` and ``overconfidence = 1`` that is exactly the Bayes posterior of the
true option given ``z`` (the log-likelihood of "t = i" is ``signal · q · z_i`` plus a
constant), so the reports are calibrated, confidence rises with ``q`` and predicts
correctness; ``q = 0`` gives the uniform distribution (nothing in view, nothing
claimed). ``bias`` makes the errors systematic (and the reports slightly
overconfident in the confuser); ``overconfidence > 1`` sharpens every report, as raw
LLM probabilities are.

Parameters live in :class:`StandInParams`; named profiles (:data:`PROFILES`) select a
set by the worker's model name, and a JSON file (``models.*.path``) can override any of
them. ``docs/standin.md`` says where each value comes from.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from commcp_runtime.errors import CommCPError


@dataclass(frozen=True)
class StandInParams:
    """Every parameter of the simulated VLM and LLM roles (see ``docs/standin.md``)."""

    # VLM role: answers, view relevance, exploration values.
    vlm_signal: float = 3.5  # evidence strength of the true option at full view quality
    vlm_overconfidence: float = 1.0  # 1: the observer's Bayes posterior
    vlm_confusion_bias: float = 0.5  # pull towards the systematic confuser
    existence_yes_bias: float = 0.5  # pull towards "yes" in existence questions
    pixel_scale: float = 0.001  # image fraction at which a sighting reaches quality 1 - 1/e
    relevance_mid: float = 0.5  # view relevance P(Yes) = sigmoid((q - mid) / width)
    relevance_width: float = 0.08
    absence_weight: float = 0.85  # the most an absence ("no") is trusted
    count_exponent: float = 2.0  # counting quality: (share of the room's objects detected) ** this
    room_recognition: float = 0.3  # how surely a view tells an object of another room from the named one
    # LLM role: relevance of an observed object to a partner's target.
    llm_signal: float = 2.5
    llm_overconfidence: float = 1.0
    llm_relevance_bias: float = 0.8  # pull of an unrelated ("C") object towards "relevant" (B)
    llm_analysis_share: float = 0.5  # share of the choice noise that comes from the sampled analysis
    # Semantic value prompts.
    direction_radius: float = 2.5
    target_weight: float = 10.0
    min_pixels: int = 1

    def __post_init__(self) -> None:
        positive = (
            "vlm_signal",
            "vlm_overconfidence",
            "pixel_scale",
            "relevance_width",
            "llm_signal",
            "llm_overconfidence",
            "direction_radius",
            "count_exponent",
        )
        for name in positive:
            if not float(getattr(self, name)) > 0:
                raise CommCPError(f"stand-in parameter {name} must be > 0, got {getattr(self, name)}")
        for name in ("room_recognition", "llm_analysis_share"):
            if not 0.0 <= float(getattr(self, name)) <= 1.0:
                raise CommCPError(f"stand-in parameter {name} must be in [0, 1], got {getattr(self, name)}")
        if not 0.0 < self.absence_weight <= 1.0:
            raise CommCPError(f"stand-in parameter absence_weight must be in (0, 1], got {self.absence_weight}")
        for name in ("vlm_confusion_bias", "existence_yes_bias", "llm_relevance_bias", "target_weight"):
            if float(getattr(self, name)) < 0:
                raise CommCPError(f"stand-in parameter {name} must be >= 0, got {getattr(self, name)}")

    def with_file(self, path: str | Path) -> StandInParams:
        """These parameters with the fields of a JSON object file replaced."""
        try:
            data = json.loads(Path(path).read_text())
        except FileNotFoundError:
            raise CommCPError(f"stand-in parameter file {path} does not exist") from None
        except (OSError, json.JSONDecodeError) as exc:
            raise CommCPError(f"stand-in parameter file {path} is not readable JSON ({exc})") from None
        if not isinstance(data, dict):
            raise CommCPError(f"stand-in parameter file {path} must hold a JSON object")
        known = {f.name: f.type for f in fields(self)}
        unknown = sorted(set(data) - set(known))
        if unknown:
            raise CommCPError(f"stand-in parameter file {path}: unknown keys {unknown}; known: {sorted(known)}")
        cast: dict[str, Any] = {k: (int(v) if k in INTEGER_PARAMS else float(v)) for k, v in data.items()}
        return replace(self, **cast)


INTEGER_PARAMS = ("min_pixels",)
DEFAULT = StandInParams()
PROFILES: dict[str, StandInParams] = {
    "oracle": DEFAULT,
    # The sensitivity sweep over the LLM role (docs/standin.md): how reliable and how
    # well calibrated the relevance judgments are.
    "oracle-llm-strong": replace(DEFAULT, llm_signal=4.0, llm_relevance_bias=0.4),
    "oracle-llm-weak": replace(DEFAULT, llm_signal=1.5, llm_relevance_bias=1.2),
    "oracle-llm-overconfident": replace(DEFAULT, llm_overconfidence=3.0),
}


def profile(name: str) -> StandInParams:
    """The parameters of a named stand-in (``oracle`` or ``oracle-<profile>``)."""
    if name in PROFILES:
        return PROFILES[name]
    if name.startswith("oracle-"):
        raise CommCPError(f"unknown oracle profile {name!r}; known: {', '.join(PROFILES)}")
    return DEFAULT  # any other model name served by the oracle backend: the defaults


def content_seed(*parts: object) -> int:
    """A seed from the content of a query (canonical JSON, SHA-256)."""
    blob = json.dumps(parts, sort_keys=True, default=str)
    return int.from_bytes(hashlib.sha256(blob.encode()).digest()[:16], "big")


def sighting_quality(pixels: int, image_pixels: int, pixel_scale: float) -> float:
    """How well one sighting shows an object: 1 - exp(-(pixel fraction) / scale).

    Pixel count stands for size, distance and occlusion together: a far, small or
    half-hidden object covers few pixels."""
    if image_pixels <= 0 or pixels <= 0:
        return 0.0
    return 1.0 - math.exp(-(pixels / image_pixels) / pixel_scale)


def observe(
    n: int,
    true_index: int | None,
    strength: float,
    seed: int,
    confuser: int | None = None,
    bias: float = 0.0,
    overconfidence: float = 1.0,
    sample_seed: int | None = None,
    sample_share: float = 0.0,
) -> list[float]:
    """The reported probabilities of the observer model (see the module docstring).

    ``strength`` is ``signal · q``; with ``strength == 0`` (or no true option) the report
    is uniform, whatever the bias. With a ``sample_seed``, a share ``sample_share`` of the
    noise's variance comes from that seed's generator instead of the content's (the noise
    stays standard normal): the part of a reasoning model's belief that changes with its
    sampled reasoning."""
    rng = np.random.default_rng(seed)
    z = rng.standard_normal(n)
    if sample_seed is not None and sample_share > 0:
        fresh = np.random.default_rng(sample_seed).standard_normal(n)
        z = math.sqrt(1.0 - sample_share) * z + math.sqrt(sample_share) * fresh
    if true_index is None or strength <= 0:
        return [1.0 / n] * n
    z[true_index] += strength
    if confuser is not None and confuser != true_index:
        z[confuser] += bias
    logits = overconfidence * strength * z
    exp = np.exp(logits - logits.max())
    return [float(p) for p in exp / exp.sum()]


def sigmoid(x: float) -> float:
    return 1.0 / (1.0 + math.exp(-x)) if x >= 0 else math.exp(x) / (1.0 + math.exp(x))


def expected_calibration_error(confidences: list[float], correct: list[bool], bins: int = 10) -> float:
    """ECE: the bin-weighted mean |accuracy - confidence| over equal-width confidence bins."""
    conf = np.asarray(confidences, dtype=np.float64)
    hits = np.asarray(correct, dtype=np.float64)
    index = np.minimum((conf * bins).astype(int), bins - 1)
    total = 0.0
    for b in range(bins):
        mask = index == b
        if mask.any():
            total += mask.sum() * abs(hits[mask].mean() - conf[mask].mean())
    return float(total / max(len(conf), 1))
