"""The report's per-method message rows: frontier choices changed by messages, precision."""

from __future__ import annotations

from commcp_apps.evaluation.messages import message_effect, message_effect_table
from commcp_apps.evaluation.records import EpisodeRecord

from .test_metrics import rec


def counted(method: str, scene: str, robots: list[tuple[int, int]], objects: int, precise: int) -> EpisodeRecord:
    r = rec(method, scene, 0, [(10.0, True)])
    assert r.result is not None
    r.result["robots"] = [{"messages_sent": 1, "frontier_with_messages": w, "frontier_changed": c} for w, c in robots]
    r.result["message_objects"] = objects
    r.result["message_objects_in_evidence_room"] = precise
    return r


def test_counters_are_summed_over_robots_and_episodes() -> None:
    e = message_effect([counted("no-cp", "a", [(10, 4), (6, 0)], 8, 2), counted("no-cp", "b", [(4, 1)], 2, 2)])
    assert (e.episodes, e.with_messages, e.changed, e.objects, e.precise) == (2, 20, 5, 10, 4)
    assert e.changed_share == 0.25 and e.precision == 0.4


def test_table_has_a_row_per_method_and_dashes_for_old_records() -> None:
    groups = {
        "commcp": [counted("commcp", "a", [(10, 2), (10, 3)], 4, 3)],
        "no-cp": [counted("no-cp", "a", [(10, 5), (10, 5)], 10, 4)],
        "mmeuc": [counted("mmeuc", "a", [(0, 0), (0, 0)], 0, 0)],
        "old": [rec("commcp", "a", 0, [(10.0, True)])],  # made before the counters
    }
    rows = {line.split(" | ")[0].strip("| "): line for line in message_effect_table(groups) if line.startswith("| ")}
    assert rows["commcp"] == "| commcp | 1 | 20 | 5 | 0.250 | 4 | 0.750 |"
    assert rows["no-cp"] == "| no-cp | 1 | 20 | 10 | 0.500 | 10 | 0.400 |"
    assert rows["mmeuc"] == "| mmeuc | 1 | 0 | 0 | – | 0 | – |"
    assert rows["old"] == "| old | 0 | – | – | – | – | – |"
