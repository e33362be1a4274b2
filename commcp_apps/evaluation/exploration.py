"""How far the robots explored before they stopped, per method (pure, no I/O).

Read from each episode result's robots (``stop_reason``, ``coverage``, ``finish_time``,
``path_length``, recorded by the sim host since issue 28) and questions (``forced``):

- **coverage at stop**: per robot, the share of the floor reachable from its start that
  its frames had seen as floor when it stopped (``sim_host.coverage``); the mean over the
  robots that recorded one, and the same over the robots that gave up (no frontier left).
- **gave up**: the share of robots whose stop was "no frontier left" (forced answers before
  T_max); **stop / T_max** and **path** their median stop time and path length.
- **forced**: the share of answered questions whose answer was forced (given up or T_max).
"""

from __future__ import annotations

import statistics
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from commcp_apps.evaluation.records import EpisodeRecord

NAN = float("nan")


@dataclass(frozen=True)
class StopSummary:
    robots: int  # robots that recorded a stop (coverage >= 0)
    coverage: float  # mean coverage at stop
    gave_up: float  # share of those robots that gave up
    gave_up_coverage: float  # mean coverage at stop of those that gave up
    gave_up_stop: float  # median stop time / T_max of those that gave up
    gave_up_path_m: float  # median path length of those that gave up
    forced: float  # share of answered questions answered by force


def _robots(rec: EpisodeRecord) -> list[dict[str, Any]]:
    result = rec.result or {}
    return [r for r in result.get("robots", ()) if float(r.get("coverage", -1.0)) >= 0.0]


def _forced(records: Sequence[EpisodeRecord]) -> float:
    answered = [q for rec in records for q in (rec.result or {}).get("questions", ()) if q.get("letter")]
    return sum(bool(q.get("forced")) for q in answered) / len(answered) if answered else NAN


def _mean(values: list[float]) -> float:
    return statistics.fmean(values) if values else NAN


def _median(values: list[float]) -> float:
    return statistics.median(values) if values else NAN


def stop_summary(records: Sequence[EpisodeRecord]) -> StopSummary:
    """The stops of every robot of ``records`` (one method's episodes)."""
    rows = [(r, float((rec.result or {})["t_max"])) for rec in records for r in _robots(rec)]
    quit_ = [(r, t_max) for r, t_max in rows if r.get("stop_reason") == "gave_up"]
    return StopSummary(
        robots=len(rows),
        coverage=_mean([float(r["coverage"]) for r, _ in rows]),
        gave_up=len(quit_) / len(rows) if rows else NAN,
        gave_up_coverage=_mean([float(r["coverage"]) for r, _ in quit_]),
        gave_up_stop=_median([float(r["finish_time"]) / t_max for r, t_max in quit_]),
        gave_up_path_m=_median([float(r["path_length"]) for r, _ in quit_]),
        forced=_forced(records),
    )


def _pct(x: float) -> str:
    return "–" if x != x else f"{100 * x:.0f} %"


def _num(x: float, digits: int) -> str:
    return "–" if x != x else f"{x:.{digits}f}"


def stop_table(groups: dict[str, list[EpisodeRecord]]) -> list[str]:
    """Markdown rows: per method, coverage at stop and the share of forced answers."""
    rows = [
        "| method | robots | coverage at stop | gave up | coverage when giving up | "
        "stop / T_max (gave up, median) | path (gave up, median, m) | forced answers |",
        "|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for name, recs in groups.items():
        s = stop_summary(recs)
        rows.append(
            f"| {name} | {s.robots} | {_pct(s.coverage)} | {_pct(s.gave_up)} | {_pct(s.gave_up_coverage)} | "
            f"{_num(s.gave_up_stop, 2)} | {_num(s.gave_up_path_m, 1)} | {_pct(s.forced)} |"
        )
    return rows
