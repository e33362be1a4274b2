"""Coverage at stop and forced answers are read from the episode results and reported."""

from __future__ import annotations

import math
from typing import Any

from commcp_apps.evaluation.exploration import stop_summary, stop_table
from commcp_apps.evaluation.records import OK, EpisodeRecord


def _robot(rid: str, reason: str, coverage: float, finish: float, path: float) -> dict[str, Any]:
    return {"rid": rid, "stop_reason": reason, "coverage": coverage, "finish_time": finish, "path_length": path}


def _record(run_id: str, robots: list[dict[str, Any]], forced: list[bool]) -> EpisodeRecord:
    questions = [{"qid": f"q{i}", "letter": "A", "forced": f} for i, f in enumerate(forced)]
    result = {"method": "mmfbe", "t_max": 100.0, "robots": robots, "questions": questions}
    return EpisodeRecord(run_id, OK, result=result)


def test_stop_summary_reads_coverage_stop_reasons_and_forced_answers() -> None:
    recs = [
        _record("a", [_robot("r0", "gave_up", 0.2, 10.0, 5.0), _robot("r1", "answered", 0.9, 50.0, 40.0)], [True]),
        _record("b", [_robot("r0", "gave_up", 0.4, 30.0, 15.0), _robot("r1", "time_out", 0.7, 100.0, 90.0)], [False]),
    ]
    s = stop_summary(recs)
    assert s.robots == 4
    assert math.isclose(s.coverage, (0.2 + 0.9 + 0.4 + 0.7) / 4)
    assert s.gave_up == 0.5
    assert math.isclose(s.gave_up_coverage, 0.3)
    assert math.isclose(s.gave_up_stop, 0.2) and math.isclose(s.gave_up_path_m, 10.0)
    assert s.forced == 0.5


def test_records_without_coverage_are_left_out_and_shown_as_dashes() -> None:
    old = _record("old", [{"rid": "r0", "finish_time": 5.0, "path_length": 1.0}], [])
    s = stop_summary([old])
    assert s.robots == 0 and math.isnan(s.coverage) and math.isnan(s.forced)
    rows = stop_table({"mmfbe": [old]})
    assert rows[0].startswith("| method | robots | coverage at stop")
    assert rows[-1] == "| mmfbe | 0 | – | – | – | – | – | – |"


def test_the_table_has_one_row_per_method() -> None:
    recs = [_record("a", [_robot("r0", "gave_up", 0.25, 10.0, 5.0)], [True, True, False, False])]
    rows = stop_table({"mmfbe": recs, "commcp": recs})
    assert [r.split(" | ")[0] for r in rows[2:]] == ["| mmfbe", "| commcp"]
    assert "| 25 % |" in rows[2] and rows[2].endswith("| 50 % |")
