"""The report's paired comparisons with CommCP and its seed-spread table."""

from __future__ import annotations

from commcp_apps.evaluation.records import EpisodeRecord
from commcp_apps.evaluation.report import paired_section, seed_spread

from .test_metrics import rec


def groups() -> dict[str, list[EpisodeRecord]]:
    commcp = [rec("commcp", s, 0, [(10.0, True), (90.0, True)], ntc=0.3) for s in ("a", "b", "c")]
    no_cp = [
        rec("no-cp", "a", 0, [(10.0, True), (90.0, False)], ntc=0.5),
        rec("no-cp", "b", 0, [(50.0, True), (90.0, True)], ntc=0.4),
        rec("no-cp", "c", 0, [(10.0, True), (90.0, True)], ntc=0.3),
    ]
    mmfbe = [rec("mmfbe", "a", seed, [(10.0, True), (90.0, False)], ntc=0.9) for seed in (0, 1, 2)]
    return {"commcp": commcp, "no-cp": no_cp, "mmfbe": mmfbe}


def test_paired_differences_with_standard_errors() -> None:
    rows = {line.split(" | ")[0].strip("| "): line for line in paired_section(groups()) if line.startswith("| ")}
    # final SR: CommCP 1.0 on a, b, c; no-cp 0.5, 1.0, 1.0 -> +0.167 ± 0.167; NTC -0.2, -0.1, 0 -> -0.1 ± 0.058
    assert "| no-cp | 3 |" in rows["no-cp"]
    assert "+0.167 ± 0.167" in rows["no-cp"] and "-0.100 ± 0.058" in rows["no-cp"]
    assert "| mmfbe | 1 |" in rows["mmfbe"] and "–" in rows["mmfbe"]  # one shared pair: no SE


def test_seed_spread_is_zero_for_a_deterministic_method() -> None:
    g = groups()
    g["commcp"].append(rec("commcp", "a", 1, [(10.0, True), (90.0, False)], ntc=0.6))
    lines = seed_spread(g)
    assert "| mmfbe | 1 | 0.000 | 0.000 |" in lines
    assert "| commcp | 1 | 0.300 | 0.500 |" in lines
    assert not any(line.startswith("| no-cp") for line in lines)
