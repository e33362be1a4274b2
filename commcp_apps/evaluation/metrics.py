"""Pure metrics over episode records (no processes, no I/O).

Definitions (stated in the report):

- ``SR(τ)`` of an episode: the fraction of its questions answered correctly at a time
  ``<= τ · T_max`` (``time_answered / t_max`` of the correct answers; forced answers
  count at the time they were given). A method's curve is the mean over its n episodes;
  the band is its 95 % confidence interval from Student's t at n − 1 degrees of freedom
  (± t₀.₉₇₅,ₙ₋₁ standard errors: 4.30 at n = 3, 2.09 at n = 20, → 1.96).
- final SR: the episode's ``success_rate``; completion: ``completion_time`` (s); NTC:
  ``completion_time / t_max``; messages: the charged publications (calibrated messages + shared answers).
- NTC advantage over MMFBE in a size bucket: mean over the (scene, seed) pairs both
  methods ran of ``NTC(MMFBE) − NTC(method)``; positive means the method finishes earlier.
- paired difference of a value between two groups: mean and standard error (sample
  standard deviation / √n) over the n (scene, seed) pairs both ran of ``value(a) − value(b)``.
"""

from __future__ import annotations

import functools
import math
import statistics
from collections import defaultdict
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Any

from commcp_apps.evaluation.records import EpisodeRecord, ResultSummary

BUCKETS: tuple[tuple[str, float, float], ...] = (
    ("<150 m²", 0.0, 150.0),
    ("150–250 m²", 150.0, 250.0),
    (">=250 m²", 250.0, float("inf")),
)
DEFAULT_TAUS = tuple(i / 100 for i in range(101))


def method_of(rec: EpisodeRecord) -> str:
    return rec.summary.method


def scene_of(rec: EpisodeRecord) -> str:
    """The scene's identity: its file's sha256 (the same scene whatever path a run gave it)."""
    return rec.provenance.scene_sha256 or rec.config.scene_path


def seed_of(rec: EpisodeRecord) -> int:
    return rec.config.seed


def robots_of(rec: EpisodeRecord) -> int:
    return rec.config.robots


def rate_of(rec: EpisodeRecord) -> float:
    return rec.config.message_rate


def bucket_of(area_m2: float) -> str:
    return next(name for name, lo, hi in BUCKETS if lo <= area_m2 < hi)


def sr_at(res: ResultSummary, tau: float) -> float:
    """SR(τ) of one episode result."""
    questions = res.questions
    if not questions:
        return 0.0
    limit = tau * res.t_max
    hits = sum(1 for q in questions if q.correct and 0.0 <= q.time_answered <= limit)
    return hits / len(questions)


def sr_curve(results: Sequence[ResultSummary], taus: Sequence[float] = DEFAULT_TAUS) -> list[float]:
    """Mean SR(τ) over episodes, at each τ."""
    if not results:
        return [0.0 for _ in taus]
    return [statistics.fmean(sr_at(r, t) for r in results) for t in taus]


Z95 = 1.959964  # two-sided 95 % normal quantile, the limit of t95 for large n


@functools.cache
def t95(n: int) -> float:
    """The two-sided 95 % quantile of Student's t for the mean of ``n`` values (n − 1 degrees
    of freedom): the half-width of a 95 % interval in standard errors (nan for n < 2)."""
    if n < 2:
        return math.nan
    from scipy.stats import t

    return float(t.ppf(0.975, n - 1))


def ci95(se: float, n: int) -> float:
    """The half-width of the 95 % t-interval of a mean with standard error ``se`` over ``n`` values."""
    return t95(n) * se


@dataclass(frozen=True)
class Band:
    """A mean curve over ``n`` episodes and its 95 % t-interval band."""

    mean: list[float]
    low: list[float]
    high: list[float]
    n: int = 0


def sr_band(records: Sequence[EpisodeRecord], taus: Sequence[float] = DEFAULT_TAUS) -> Band:
    """The mean SR(τ) over the n episodes and its 95 % confidence band at each τ: ± t95(n)
    standard errors of the mean (no band for a single episode)."""
    results = [r.summary for r in records]
    mean = sr_curve(results, taus)
    n = len(results)
    if n < 2:
        return Band(mean, mean, mean, n)
    half = [ci95(statistics.stdev(sr_at(r, t) for r in results) / math.sqrt(n), n) for t in taus]
    pairs = list(zip(mean, half, strict=True))
    return Band(mean, [x - h for x, h in pairs], [x + h for x, h in pairs], n)


def mean_se(values: Sequence[float]) -> tuple[float, float]:
    """Mean and standard error of the mean (nan for fewer than two values)."""
    if not values:
        return math.nan, math.nan
    se = statistics.stdev(values) / math.sqrt(len(values)) if len(values) > 1 else math.nan
    return statistics.fmean(values), se


def group(records: Iterable[EpisodeRecord], key: Callable[[EpisodeRecord], Any]) -> dict[Any, list[EpisodeRecord]]:
    out: dict[Any, list[EpisodeRecord]] = defaultdict(list)
    for rec in records:
        out[key(rec)].append(rec)
    return dict(out)


@dataclass(frozen=True)
class Summary:
    episodes: int
    sr_04: float
    sr_08: float
    final_sr: float
    completion_s: float
    ntc: float
    messages: float  # charged publications per episode: calibrated messages + shared answers
    answers_shared: float = math.nan  # of messages, per episode; nan when a record predates the count


def summarize(records: Sequence[EpisodeRecord]) -> Summary:
    results = [r.summary for r in records]
    if not results:
        return Summary(0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    return Summary(
        episodes=len(results),
        sr_04=statistics.fmean(sr_at(r, 0.4) for r in results),
        sr_08=statistics.fmean(sr_at(r, 0.8) for r in results),
        final_sr=statistics.fmean(r.success_rate for r in results),
        completion_s=statistics.fmean(r.completion_time for r in results),
        ntc=statistics.fmean(r.ntc for r in results),
        messages=statistics.fmean(r.messages for r in results),
        answers_shared=(
            statistics.fmean(r.answers_shared for r in results if r.answers_shared is not None)
            if all(r.answers_shared is not None for r in results)
            else math.nan
        ),
    )


def accuracy_by_qtype(records: Sequence[EpisodeRecord]) -> dict[str, float]:
    """Fraction of questions answered correctly (at any time), per question type."""
    hits: dict[str, list[bool]] = defaultdict(list)
    for rec in records:
        for q in rec.summary.questions:
            hits[q.qtype].append(q.correct)
    return {k: sum(v) / len(v) for k, v in sorted(hits.items())}


def pair_key(rec: EpisodeRecord) -> tuple[str, int]:
    return scene_of(rec), seed_of(rec)


def ntc_advantage(method_recs: Sequence[EpisodeRecord], base_recs: Sequence[EpisodeRecord]) -> dict[str, Paired]:
    """Per size bucket: the paired NTC(base) − NTC(method), mean ± standard error over pairs."""
    base = {pair_key(r): r.summary.ntc for r in base_recs}
    diffs: dict[str, list[float]] = defaultdict(list)
    for rec in method_recs:
        key = pair_key(rec)
        if key in base:
            diffs[bucket_of(rec.summary.area_m2)].append(base[key] - rec.summary.ntc)
    return {name: Paired(*mean_se(diffs[name]), len(diffs[name])) for name, _, _ in BUCKETS if diffs.get(name)}


def ntc_of(rec: EpisodeRecord) -> float:
    return rec.summary.ntc


def final_sr_of(rec: EpisodeRecord) -> float:
    return rec.summary.success_rate


def completion_of(rec: EpisodeRecord) -> float:
    return rec.summary.completion_time


def sr_of(tau: float) -> Callable[[EpisodeRecord], float]:
    """SR(τ) of one episode record."""
    return lambda rec: sr_at(rec.summary, tau)


@dataclass(frozen=True)
class SeedSpread:
    """Over the ``scenes`` run with two seeds or more: the largest max − min of NTC and of final SR."""

    scenes: int
    ntc: float
    final_sr: float


def seed_spread(records: Iterable[EpisodeRecord]) -> SeedSpread | None:
    """How much a scene's result varies over its seeds (0 for a deterministic method); None
    when no scene has two seeds."""
    by_scene = group(records, scene_of)
    multi = [rs for rs in by_scene.values() if len(rs) > 1]
    if not multi:
        return None

    def spread(value: Callable[[EpisodeRecord], float]) -> float:
        return max(max(map(value, rs)) - min(map(value, rs)) for rs in multi)

    return SeedSpread(len(multi), spread(ntc_of), spread(final_sr_of))


@dataclass(frozen=True)
class Paired:
    """A paired difference: mean and standard error over ``n`` pairs (nan where undefined)."""

    mean: float
    se: float
    n: int


def paired_difference(
    a_recs: Sequence[EpisodeRecord], b_recs: Sequence[EpisodeRecord], value: Callable[[EpisodeRecord], float]
) -> Paired:
    """``value(a) − value(b)`` over the (scene, seed) pairs both groups ran: mean ± standard error."""
    base = {pair_key(r): value(r) for r in b_recs}
    diffs = [value(r) - base[pair_key(r)] for r in a_recs if pair_key(r) in base]
    return Paired(*mean_se(diffs), len(diffs))


def common_pairs(groups: Iterable[Sequence[EpisodeRecord]]) -> set[tuple[str, int]]:
    """The (scene, seed) pairs present in every group (for comparisons on equal ground)."""
    sets = [{pair_key(r) for r in recs} for recs in groups]
    return set.intersection(*sets) if sets else set()


def restrict(records: Iterable[EpisodeRecord], pairs: set[tuple[str, int]]) -> list[EpisodeRecord]:
    return [r for r in records if pair_key(r) in pairs]


def backends(records: Iterable[EpisodeRecord]) -> list[str]:
    return sorted({r.summary.backend or "unknown" for r in records})
