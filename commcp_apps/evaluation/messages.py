"""What messages did, per method: how often they changed the chosen frontier, and how
precise they were (read from the episode results; the precision's ground truth is the sim's).

* **frontier choices with messages**: a robot's frontier choices made on a value map that
  held partners' messages (``RobotResult.frontier_with_messages``); **changed**: those where
  the same draw on the map without the messages chose another frontier
  (``frontier_changed``); both summed over robots and episodes.
* **precision**: of the objects the episode's messages kept (``message_objects``), the share
  standing in a room that holds the evidence of the question the message answers
  (``message_objects_in_evidence_room``), pooled over episodes.

Records made before these were counted carry none of the fields and show "–".
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from commcp_apps.evaluation.records import EpisodeRecord


@dataclass(frozen=True)
class MessageEffect:
    episodes: int  # episodes whose results carry the counters
    with_messages: int
    changed: int
    objects: int
    precise: int

    @property
    def changed_share(self) -> float | None:
        return self.changed / self.with_messages if self.with_messages else None

    @property
    def precision(self) -> float | None:
        return self.precise / self.objects if self.objects else None


def _counted(result: dict[str, Any]) -> bool:
    robots = result.get("robots") or []
    return "message_objects" in result and all("frontier_changed" in r for r in robots)


def message_effect(records: Sequence[EpisodeRecord]) -> MessageEffect:
    """The counters of ``records`` summed (only results that carry them)."""
    results = [r.result for r in records if r.result is not None and _counted(r.result)]
    robots = [rob for res in results for rob in res["robots"]]
    return MessageEffect(
        episodes=len(results),
        with_messages=sum(int(rob["frontier_with_messages"]) for rob in robots),
        changed=sum(int(rob["frontier_changed"]) for rob in robots),
        objects=sum(int(res["message_objects"]) for res in results),
        precise=sum(int(res["message_objects_in_evidence_room"]) for res in results),
    )


def _share(x: float | None) -> str:
    return "–" if x is None else f"{x:.3f}"


def message_effect_table(groups: dict[str, list[EpisodeRecord]]) -> list[str]:
    """Per method: frontier choices with messages, how many messages changed, kept objects, precision."""
    rows = [
        "| method | episodes | frontier choices with messages | changed by messages | share changed | "
        "kept objects | precision |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for name, recs in groups.items():
        e = message_effect(recs)
        if not e.episodes:
            rows.append(f"| {name} | 0 | – | – | – | – | – |")
            continue
        rows.append(
            f"| {name} | {e.episodes} | {e.with_messages} | {e.changed} | {_share(e.changed_share)} | "
            f"{e.objects} | {_share(e.precision)} |"
        )
    return [
        "What messages did: frontier choices made on a value map holding partners' messages, how "
        "many of them the same draw without the messages would have made differently, and the "
        "precision of the kept objects (share in a room holding the question's evidence; the "
        "sim's answer key), summed over robots and episodes:",
        "",
        *rows,
    ]
