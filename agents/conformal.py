"""Split conformal prediction for the relevance options (KnowNo style, paper §IV-B).

For a calibration set of probabilities ``p_i`` that the model gave to each example's
**true** option, the non-conformity score is ``s_i = 1 - p_i``. With ``n`` scores and
miscoverage ``eps``, ``q_hat`` is the ``ceil((n + 1)(1 - eps)) / n`` empirical quantile of
the scores (method "higher"), and an option is kept when ``p >= 1 - q_hat``. On
exchangeable test data the true option is kept with probability >= 1 - eps (marginal).

CommCP keeps two calibration sets and two thresholds, each with its own miscoverage:
option A (the observed object may be the target; the paper's eps1 = 0.4, the 0.6 quantile)
and option B (highly relevant; eps1 = 0.18, the 0.82 quantile).
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Sequence
from dataclasses import MISSING, asdict, dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from commcp_runtime.errors import CommCPError
from commcp_runtime.files import write_atomic
from commcp_runtime.inputs import read_json_file

FORMAT = "commcp.Thresholds/2"
OLD_FORMATS = ("commcp.Thresholds/1",)  # one eps1 for both options


def conformal_quantile(scores: Sequence[float], eps: float) -> float:
    """``q_hat``: the ceil((n+1)(1-eps))/n "higher" quantile of non-conformity ``scores``.

    Returns ``inf`` when ``n`` is too small for the requested coverage (keep everything).
    """
    if not 0.0 < eps < 1.0:
        raise CommCPError(f"miscoverage eps must be in (0, 1), got {eps}")
    n = len(scores)
    if n == 0:
        raise CommCPError("conformal calibration needs at least one calibration score")
    rank = math.ceil((n + 1) * (1.0 - eps))
    if rank > n:
        return math.inf
    return float(np.sort(np.asarray(scores, dtype=np.float64))[rank - 1])


def probability_threshold(true_option_probs: Sequence[float], eps: float) -> float:
    """The probability an option needs to be kept: ``1 - q_hat`` of the scores ``1 - p``."""
    q_hat = conformal_quantile([1.0 - p for p in true_option_probs], eps)
    return max(0.0, 1.0 - q_hat) if math.isfinite(q_hat) else 0.0


@dataclass(frozen=True)
class Thresholds:
    """Calibrated thresholds for options A and B, their miscoverages and their provenance."""

    a: float
    b: float
    eps1_a: float
    eps1_b: float
    n_a: int
    n_b: int
    model: str
    backend: str
    command: str = ""
    pairs_hash: str = ""
    # The LLM temperature the scores were tempered to (agent.llm_temperature); files made
    # before it was recorded were calibrated on the untempered probabilities, T = 1.
    temperature: float = 1.0

    def keeps(self, option: str, probability: float) -> bool:
        if option == "A":
            return probability >= self.a
        if option == "B":
            return probability >= self.b
        return False

    def save(self, path: str | Path) -> Path:
        path = Path(path)
        write_atomic(path, json.dumps({"format": FORMAT, **asdict(self)}, indent=2, sort_keys=True) + "\n")
        return path

    @classmethod
    def load(cls, path: str | Path) -> Thresholds:
        """A thresholds file of the current format; CommCPError "<path>: <problem>"
        naming the problem (missing, not JSON, old format, missing or ill-typed fields)."""
        data = _read_format(path)
        missing = [f.name for f in fields(cls) if f.name not in data and f.default is MISSING]
        unknown = sorted(set(data) - {f.name for f in fields(cls)})
        if missing or unknown:
            what = f"missing {', '.join(missing)}" if missing else f"unknown field(s) {', '.join(unknown)}"
            raise CommCPError(f"{path}: {what}")
        _check_types(path, data)
        out = cls(**data)
        if not (0.0 <= out.a <= 1.0 and 0.0 <= out.b <= 1.0):
            raise CommCPError(f"{path}: thresholds must lie in [0, 1]")
        if not (0.0 < out.eps1_a < 1.0 and 0.0 < out.eps1_b < 1.0):
            raise CommCPError(f"{path}: eps1_a and eps1_b must lie in (0, 1)")
        if out.n_a < 0 or out.n_b < 0:
            raise CommCPError(f"{path}: n_a and n_b must be >= 0")
        if out.temperature <= 0:
            raise CommCPError(f"{path}: temperature must be > 0")
        return out

    def digest(self) -> str:
        return hashlib.sha256(json.dumps(asdict(self), sort_keys=True).encode()).hexdigest()[:16]


_FIELD_TYPES: dict[str, type | tuple[type, ...]] = {
    "a": (int, float),
    "b": (int, float),
    "eps1_a": (int, float),
    "eps1_b": (int, float),
    "n_a": int,
    "n_b": int,
    "model": str,
    "backend": str,
    "command": str,
    "pairs_hash": str,
    "temperature": (int, float),
}
_FIELD_NAMES: dict[type | tuple[type, ...], str] = {(int, float): "a number", int: "an integer", str: "a string"}


def _check_types(path: str | Path, data: dict[str, Any]) -> None:
    """Every field of a thresholds file has its type (CommCPError naming the first that has not)."""
    for name, kinds in _FIELD_TYPES.items():
        if name == "temperature" and name not in data:
            continue  # made before temperatures were recorded: the default, 1
        value = data.get(name, "")
        if (
            not isinstance(value, kinds)
            or isinstance(value, bool)
            or (isinstance(value, float) and not math.isfinite(value))
        ):
            raise CommCPError(f"{path}: {name} must be {_FIELD_NAMES[kinds]}, got {value!r}")


def _read_format(path: str | Path) -> dict[str, Any]:
    """The JSON object of a thresholds file of the current format, without its format field."""
    data = read_json_file(path, "thresholds")
    if not isinstance(data, dict):
        raise CommCPError(f"{path}: expected a JSON object, got a JSON {type(data).__name__}")
    found = data.pop("format", None)
    if found in OLD_FORMATS:
        made = f" (it was made with `{data['command']}`)" if data.get("command") else ""
        raise CommCPError(
            f"{path}: an old {found} thresholds file, one eps1 for both options; "
            f"re-run `commcp calibrate`{made} to write a {FORMAT} file"
        )
    if found != FORMAT:
        raise CommCPError(f"{path}: not a {FORMAT} thresholds file (format {found!r})")
    return dict(data)


def calibrate(
    probs_a: Sequence[float],
    probs_b: Sequence[float],
    eps1_a: float,
    eps1_b: float,
    model: str,
    backend: str,
    command: str = "",
    pairs_hash: str = "",
    temperature: float = 1.0,
) -> Thresholds:
    """Thresholds from the true-option probabilities of the A and B calibration sets (tempered
    to ``temperature``), each at its own miscoverage."""
    return Thresholds(
        a=probability_threshold(probs_a, eps1_a),
        b=probability_threshold(probs_b, eps1_b),
        eps1_a=eps1_a,
        eps1_b=eps1_b,
        n_a=len(probs_a),
        n_b=len(probs_b),
        model=model,
        backend=backend,
        command=command,
        pairs_hash=pairs_hash,
        temperature=temperature,
    )


@dataclass(frozen=True)
class CoverageReport:
    coverage_a: float
    coverage_b: float
    coverage: float
    mean_set_size: float
    n: int


def coverage(thresholds: Thresholds, labelled: Sequence[tuple[str, dict[str, float]]]) -> CoverageReport:
    """Empirical coverage on held-out (true option, probabilities) pairs with true option A or B.

    The prediction set of a pair is the options among A and B whose probability passes its
    threshold; it covers when the true option is in it.
    """
    rows = [(t, p) for t, p in labelled if t in ("A", "B")]
    if not rows:
        raise CommCPError("coverage check needs held-out pairs whose true option is A or B")
    sets = [{o for o in ("A", "B") if thresholds.keeps(o, p.get(o, 0.0))} for _, p in rows]
    hits = [t in s for (t, _), s in zip(rows, sets, strict=True)]
    by = {o: [h for (t, _), h in zip(rows, hits, strict=True) if t == o] for o in ("A", "B")}
    return CoverageReport(
        coverage_a=float(np.mean(by["A"])) if by["A"] else float("nan"),
        coverage_b=float(np.mean(by["B"])) if by["B"] else float("nan"),
        coverage=float(np.mean(hits)),
        mean_set_size=float(np.mean([len(s) for s in sets])),
        n=len(rows),
    )
