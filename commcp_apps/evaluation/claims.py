"""The paper's claims, each checked on the records: the paper's number, ours with its
paired 95 % interval, and a verdict a rule gives (no judgement by hand).

An interval here is **clustered by scene**: for each scene, the mean over the seeds both
groups ran of ``value(a) − value(b)``; then the mean over scenes ± t₀.₉₇₅,ₙ₋₁ standard
errors with n the number of scenes. The seeds of one scene share the scene (and, with
common random numbers, the robots' draws), so they are not independent pairs; the scene is
the unit that is.

Verdicts, by the claim's kind:

- ``greater`` (the paper says a > b): *matches* when the interval lies above 0, *differs*
  when it lies below 0, *not resolved* when it holds 0.
- ``about`` (the paper says a ≈ b): *matches* when the interval lies within
  ±:data:`MARGIN`, *differs* when it lies wholly outside it, *not resolved* otherwise.
- ``equals`` (the paper gives a number): *matches* when the interval holds it.
- MMFBE's spread over seeds, which the paper says is none: *matches* when every spread is exactly 0.

A claim whose records are absent is *not run*.
"""

from __future__ import annotations

import math
import statistics
from collections import defaultdict
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Literal

from commcp_apps.evaluation import analysis as a
from commcp_apps.evaluation import metrics as m
from commcp_apps.evaluation.records import EpisodeRecord

MARGIN = 0.05  # SR: what "about the same" allows either way
Kind = Literal["greater", "about", "equals"]
Value = Callable[[EpisodeRecord], float]
Groups = dict[str, list[EpisodeRecord]]

MATCHES, DIFFERS, UNRESOLVED, NOT_RUN = "matches", "differs", "not resolved", "not run"
NAMES = {
    "commcp": "CommCP",
    "no-cp": "No-CP",
    "com-control": "Com-Control",
    "no-answer-sharing": "No-Answer-Sharing",
    "mmeuc": "MMEuC",
    "mmfbe": "MMFBE",
}


@dataclass(frozen=True)
class Interval:
    """A mean and its 95 % interval over ``scenes`` scenes (``pairs`` (scene, seed) pairs)."""

    mean: float
    low: float
    high: float
    scenes: int
    pairs: int

    def text(self, digits: int = 3) -> str:
        if self.scenes == 0:
            return "–"
        if math.isnan(self.low):
            return f"{self.mean:+.{digits}f} ({self._count()})"
        return f"{self.mean:+.{digits}f} [{self.low:+.{digits}f}, {self.high:+.{digits}f}] ({self._count()})"

    def _count(self) -> str:
        return f"{self.scenes} scenes" if self.pairs == self.scenes else f"{self.scenes} scenes, {self.pairs} pairs"


NO_INTERVAL = Interval(math.nan, math.nan, math.nan, 0, 0)


def interval(per_scene: dict[str, list[float]]) -> Interval:
    """The mean over scenes of each scene's mean difference, with its 95 % t-interval."""
    means = [statistics.fmean(v) for v in per_scene.values() if v]
    pairs = sum(len(v) for v in per_scene.values())
    if not means:
        return NO_INTERVAL
    mean = statistics.fmean(means)
    if len(means) < 2:
        return Interval(mean, math.nan, math.nan, 1, pairs)
    half = m.ci95(statistics.stdev(means) / math.sqrt(len(means)), len(means))
    return Interval(mean, mean - half, mean + half, len(means), pairs)


def paired(
    a_recs: Sequence[EpisodeRecord], b_recs: Sequence[EpisodeRecord], value_a: Value, value_b: Value | None = None
) -> Interval:
    """``value_a(a) − value_b(b)`` (``value_b`` defaults to ``value_a``) on the (scene, seed)
    pairs both ran, clustered by scene."""
    of_b = value_b or value_a
    base = {m.pair_key(r): of_b(r) for r in b_recs}
    per_scene: dict[str, list[float]] = defaultdict(list)
    for rec in a_recs:
        key = m.pair_key(rec)
        if key in base:
            per_scene[key[0]].append(value_a(rec) - base[key])
    return interval(per_scene)


def difference(a_iv: Interval, b_iv: Interval) -> Interval:
    """``a − b`` of two intervals over disjoint scenes (Welch: the standard errors add in
    quadrature; degrees of freedom from the smaller group, which errs wide)."""
    if a_iv.scenes < 2 or b_iv.scenes < 2:
        return NO_INTERVAL
    se = math.hypot(_se(a_iv), _se(b_iv))
    half = m.t95(min(a_iv.scenes, b_iv.scenes)) * se
    mean = a_iv.mean - b_iv.mean
    return Interval(mean, mean - half, mean + half, a_iv.scenes + b_iv.scenes, a_iv.pairs + b_iv.pairs)


def _se(iv: Interval) -> float:
    return (iv.high - iv.mean) / m.t95(iv.scenes)


def verdict(iv: Interval, kind: Kind, target: float = 0.0) -> tuple[str, str]:
    """The verdict of a claim of ``kind`` on ``iv`` and the rule's reason."""
    if iv.scenes < 2 or math.isnan(iv.low):
        return NOT_RUN if iv.scenes == 0 else UNRESOLVED, "no records" if iv.scenes == 0 else "one scene: no interval"
    if kind == "greater":
        if iv.low > 0:
            return MATCHES, "the interval lies above 0"
        if iv.high < 0:
            return DIFFERS, "the interval lies below 0: the opposite order"
        return UNRESOLVED, "the interval holds 0"
    if kind == "about":
        if iv.low >= -MARGIN and iv.high <= MARGIN:
            return MATCHES, f"the interval lies within ±{MARGIN:g}"
        if iv.low > MARGIN or iv.high < -MARGIN:
            return DIFFERS, f"the interval lies outside ±{MARGIN:g}"
        return UNRESOLVED, f"the interval reaches past ±{MARGIN:g}"
    if iv.low <= target <= iv.high:  # "equals"
        return MATCHES, f"the interval holds {target:g}"
    return DIFFERS, f"the interval excludes {target:g}"


@dataclass(frozen=True)
class Claim:
    """One row of the claims table."""

    claim: str
    paper: str
    ours: str
    verdict: str
    why: str


def claim(text: str, paper: str, iv: Interval, kind: Kind, target: float = 0.0) -> Claim:
    found, why = verdict(iv, kind, target)
    return Claim(text, paper, iv.text(), found, why)


# The 2-robot, 1 message/s claims (Sec. V-B, Fig. 4a–c): text, the paper's number, a, b,
# the value of a, the value of b (None: the same), the kind.
MAIN: tuple[tuple[str, str, str, str, Value, Value | None, Kind], ...] = (
    (
        "CommCP − MMFBE, SR@0.4 of CommCP minus SR@0.8 of MMFBE (≥ 0: CommCP is as good in half the time)",
        "0.68 − 0.65 = +0.03",
        "commcp",
        "mmfbe",
        m.sr_of(0.4),
        m.sr_of(0.8),
        "greater",
    ),
    (
        "MMFBE − CommCP, completion time (s): CommCP completes sooner",
        "594 − 445 = +149 s",
        "mmfbe",
        "commcp",
        m.completion_of,
        None,
        "greater",
    ),
    ("CommCP − No-CP, SR@0.4: calibration helps", "> 0 (Fig. 4b)", "commcp", "no-cp", m.sr_of(0.4), None, "greater"),
    ("No-CP − MMEuC, SR@0.4: No-CP about MMEuC", "≈ 0 (Fig. 4b)", "no-cp", "mmeuc", m.sr_of(0.4), None, "about"),
    ("CommCP − MMEuC, SR@0.4: communication helps", "> 0 (Fig. 4a)", "commcp", "mmeuc", m.sr_of(0.4), None, "greater"),
    ("MMFBE − MMEuC, SR@0.4: MMEuC below even MMFBE", "> 0 (Fig. 4a)", "mmfbe", "mmeuc", m.sr_of(0.4), None, "greater"),
    (
        "CommCP − Com-Control, SR@0.4: quality over quantity",
        "> 0 (Fig. 4c)",
        "commcp",
        "com-control",
        m.sr_of(0.4),
        None,
        "greater",
    ),
    (
        "Com-Control − MMEuC, final SR: Com-Control's final SR about MMEuC's",
        "≈ 0 (Fig. 4c)",
        "com-control",
        "mmeuc",
        m.final_sr_of,
        None,
        "about",
    ),
    (
        "No-Answer-Sharing − CommCP, NTC: no answer sharing is slower",
        "> 0 (Fig. 4c)",
        "no-answer-sharing",
        "commcp",
        m.ntc_of,
        None,
        "greater",
    ),
)


def main_claims(groups: Groups) -> list[Claim]:
    """The main setting's claims, CommCP's highest final SR and MMFBE's zero spread."""
    rows = [
        claim(text, paper, paired(groups.get(a_name, []), groups.get(b_name, []), va, vb), kind)
        for text, paper, a_name, b_name, va, vb, kind in MAIN
    ]
    return [*rows, *_highest_final_sr(groups), _zero_spread(groups.get("mmfbe", []))]


def _highest_final_sr(groups: Groups) -> list[Claim]:
    others = {k: v for k, v in groups.items() if k != "commcp" and v}
    if "commcp" not in groups or not others:
        return [Claim("CommCP − the best other method, final SR", "> 0 (Fig. 4a)", "–", NOT_RUN, "no records")]
    best = max(others, key=lambda k: statistics.fmean(map(m.final_sr_of, others[k])))
    return [
        claim(
            f"CommCP − the best other method ({NAMES.get(best, best)}), final SR: CommCP highest at convergence",
            "> 0 (Fig. 4a)",
            paired(groups["commcp"], others[best], m.final_sr_of),
            "greater",
        )
    ]


def _zero_spread(records: Sequence[EpisodeRecord]) -> Claim:
    text, paper = "MMFBE's spread over seeds (NTC, final SR; max over scenes)", "0 (deterministic FBE)"
    spread = m.seed_spread(records)
    if spread is None:
        return Claim(text, paper, "–", NOT_RUN, "no scene with two seeds")
    ours = f"{spread.ntc:.3f}, {spread.final_sr:.3f} ({spread.scenes} scenes)"
    if spread.ntc == 0 and spread.final_sr == 0:
        return Claim(text, paper, ours, MATCHES, "every scene gives the same result on every seed")
    return Claim(text, paper, ours, DIFFERS, "some scene's result changes with the seed")


def bucket_advantage(groups: Groups, bucket: str) -> Interval:
    """NTC(MMFBE) − NTC(CommCP) on the scenes of one size bucket."""

    def inside(recs: Sequence[EpisodeRecord]) -> list[EpisodeRecord]:
        return [r for r in recs if m.bucket_of(r.summary.area_m2) == bucket]

    return paired(inside(groups.get("mmfbe", [])), inside(groups.get("commcp", [])), m.ntc_of)


def size_claims(groups: Groups) -> list[Claim]:
    """The advantage over MMFBE by scene area (Fig. 5)."""
    small, large = (bucket_advantage(groups, name) for name in (m.BUCKETS[0][0], m.BUCKETS[-1][0]))
    return [
        claim(
            f"NTC advantage over MMFBE, {m.BUCKETS[-1][0]} minus {m.BUCKETS[0][0]}: it grows with area",
            "> 0 (Fig. 5)",
            difference(large, small),
            "greater",
        ),
        claim(f"NTC advantage over MMFBE in {m.BUCKETS[-1][0]}", "about 0.6 (Fig. 5)", large, "equals", 0.6),
    ]


def rate_claims(records: Sequence[EpisodeRecord], groups: Groups) -> list[Claim]:
    """The message-rate ablation (Fig. 4d): CommCP above MMFBE at every rate; faster
    messages, a faster start; the same final SR."""
    per_rate = a.rate_sweep(records).get("commcp", {})
    mmfbe = groups.get("mmfbe", [])
    if len(per_rate) < 2:
        return [
            Claim(
                "CommCP − MMFBE, SR@0.4, at each message rate",
                "> 0 at 0.25–4 /s (Fig. 4d)",
                "–",
                NOT_RUN,
                "no message-rate records",
            )
        ]
    rows = [
        claim(f"CommCP at {rate:g}/s − MMFBE, SR@0.4", "> 0 (Fig. 4d)", paired(recs, mmfbe, m.sr_of(0.4)), "greater")
        for rate, recs in per_rate.items()
    ]
    low, high = min(per_rate), max(per_rate)
    rows.append(
        claim(
            f"CommCP at {high:g}/s − at {low:g}/s, SR@0.4: faster messages, a faster start",
            "> 0 (Fig. 4d)",
            paired(per_rate[high], per_rate[low], m.sr_of(0.4)),
            "greater",
        )
    )
    rows.append(
        claim(
            f"CommCP at {high:g}/s − at {low:g}/s, final SR: almost identical",
            "≈ 0 (Fig. 4d)",
            paired(per_rate[high], per_rate[low], m.final_sr_of),
            "about",
        )
    )
    return rows


def team_claims(records: Sequence[EpisodeRecord], robots: int = 3) -> list[Claim]:
    """The 3-robot team (Fig. 4e): CommCP's SR rises faster than every other method's."""
    teams = {name: per.get(robots, []) for name, per in a.team_sizes(records).items()}
    mine = teams.pop("commcp", [])
    if not mine or not any(teams.values()):
        return [
            Claim(
                f"CommCP − each method, SR@0.4, {robots} robots",
                "> 0 (Fig. 4e)",
                "–",
                NOT_RUN,
                f"no {robots}-robot records",
            )
        ]
    return [
        claim(
            f"CommCP − {NAMES.get(name, name)}, SR@0.4, {robots} robots",
            "> 0 (Fig. 4e)",
            paired(mine, recs, m.sr_of(0.4)),
            "greater",
        )
        for name, recs in teams.items()
        if recs
    ]


def all_claims(records: Sequence[EpisodeRecord], groups: Groups) -> list[Claim]:
    return [*main_claims(groups), *size_claims(groups), *rate_claims(records, groups), *team_claims(records)]


def claims_table(records: Sequence[EpisodeRecord], groups: Groups) -> list[str]:
    """The report's section: the claims as a Markdown table, with a count of the verdicts."""
    rows = all_claims(records, groups)
    counts = {v: sum(r.verdict == v for r in rows) for v in (MATCHES, DIFFERS, UNRESOLVED, NOT_RUN)}
    return [
        "## The paper's claims",
        "",
        "| claim (a − b, value) | paper | ours: mean [95 % interval] | verdict | rule |",
        "|---|---|---|---|---|",
        *(f"| {r.claim} | {r.paper} | {r.ours} | {r.verdict} | {r.why} |" for r in rows),
        "",
        ", ".join(f"{n} {v}" for v, n in counts.items()) + ".",
    ]
