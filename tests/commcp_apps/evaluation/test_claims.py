"""The claims table: scene-clustered intervals and the verdict rules, on hand-made records."""

from __future__ import annotations

import math
import statistics

import pytest

from commcp_apps.evaluation import claims, metrics
from commcp_apps.evaluation.claims import DIFFERS, MATCHES, NOT_RUN, UNRESOLVED, Interval
from commcp_apps.evaluation.records import EpisodeRecord

from .test_metrics import rec


def _ntc(method: str, scene: str, seed: int, ntc: float, area: float = 100.0) -> EpisodeRecord:
    return rec(method, scene, seed, [(10.0, True), (90.0, True)], ntc=ntc, area=area)


def test_the_interval_is_over_scenes_not_over_seeds() -> None:
    a = [_ntc("no-answer-sharing", s, seed, 0.5 + d) for s, d in (("x", 0.1), ("y", 0.3)) for seed in (0, 1, 2)]
    b = [_ntc("commcp", s, seed, 0.5) for s in ("x", "y") for seed in (0, 1)]  # seed 2 not run
    iv = claims.paired(a, b, lambda r: r.summary.ntc)
    assert (iv.scenes, iv.pairs) == (2, 4)
    assert iv.mean == pytest.approx(0.2)
    # two scene means 0.1 and 0.3: SD 0.1414, SE 0.1, t(1 df) = 12.71
    assert iv.high - iv.mean == pytest.approx(12.706 * 0.1, rel=1e-3)
    assert "2 scenes, 4 pairs" in iv.text()


def test_one_scene_has_no_interval_and_is_not_resolved() -> None:
    iv = claims.paired([_ntc("a", "x", 0, 0.6)], [_ntc("b", "x", 0, 0.5)], lambda r: r.summary.ntc)
    assert iv.scenes == 1 and math.isnan(iv.low)
    assert claims.verdict(iv, "greater")[0] == UNRESOLVED
    assert claims.verdict(claims.NO_INTERVAL, "greater")[0] == NOT_RUN


@pytest.mark.parametrize(
    ("low", "high", "kind", "expected"),
    [
        (0.01, 0.2, "greater", MATCHES),
        (-0.2, -0.01, "greater", DIFFERS),
        (-0.01, 0.2, "greater", UNRESOLVED),
        (-0.04, 0.04, "about", MATCHES),
        (0.06, 0.2, "about", DIFFERS),
        (-0.2, -0.06, "about", DIFFERS),
        (0.02, 0.08, "about", UNRESOLVED),
    ],
)
def test_verdict_rules(low: float, high: float, kind: claims.Kind, expected: str) -> None:
    iv = Interval((low + high) / 2, low, high, 20, 20)
    assert claims.verdict(iv, kind)[0] == expected


def test_a_claimed_number_matches_when_the_interval_holds_it() -> None:
    assert claims.verdict(Interval(0.5, 0.4, 0.65, 20, 20), "equals", 0.6)[0] == MATCHES
    assert claims.verdict(Interval(0.2, 0.1, 0.3, 20, 20), "equals", 0.6)[0] == DIFFERS


def test_difference_of_disjoint_intervals_adds_their_errors() -> None:
    big = Interval(0.6, 0.4, 0.8, 10, 10)
    small = Interval(0.1, 0.0, 0.2, 10, 10)
    d = claims.difference(big, small)
    se = math.hypot(0.2 / metrics.t95(10), 0.1 / metrics.t95(10))
    assert d.mean == pytest.approx(0.5)
    assert d.high - d.mean == pytest.approx(metrics.t95(10) * se)


def test_mmfbe_spread_is_checked_exactly() -> None:
    same = [_ntc("mmfbe", s, seed, 0.4) for s in ("x", "y") for seed in (0, 1)]
    assert claims._zero_spread(same).verdict == MATCHES
    moved = [*same[:-1], _ntc("mmfbe", "y", 1, 0.41)]
    row = claims._zero_spread(moved)
    assert row.verdict == DIFFERS and row.ours.startswith("0.010")
    assert claims._zero_spread(same[::2]).verdict == NOT_RUN  # one seed per scene


def _groups() -> dict[str, list[EpisodeRecord]]:
    scenes = [f"s{i}" for i in range(6)]
    return {
        "commcp": [_ntc("commcp", s, 0, 0.3 + 0.01 * i) for i, s in enumerate(scenes)],
        "no-answer-sharing": [_ntc("no-answer-sharing", s, 0, 0.5 + 0.02 * i) for i, s in enumerate(scenes)],
    }


def test_table_says_not_run_where_records_are_missing() -> None:
    groups = _groups()
    records = [r for recs in groups.values() for r in recs]
    lines = claims.claims_table(records, groups)
    rows = [line for line in lines if "No-Answer-Sharing − CommCP, NTC" in line]
    assert len(rows) == 1 and f"| {MATCHES} |" in rows[0]  # NAS 0.2 + 0.01·i slower on every scene
    no_cp = next(line for line in lines if "CommCP − No-CP, SR@0.4" in line)
    assert f"| {NOT_RUN} |" in no_cp
    assert any("3 robots" in line and NOT_RUN in line for line in lines)
    assert any("message rate" in line and NOT_RUN in line for line in lines)
    counts = lines[-1]
    assert counts.startswith("1 matches") and counts.endswith("not run.")


def test_growth_with_area_compares_the_largest_bucket_with_the_smallest() -> None:
    small = [("a", 100.0, 0.50, 0.45), ("b", 120.0, 0.50, 0.47), ("c", 90.0, 0.50, 0.46)]
    large = [("d", 300.0, 0.90, 0.40), ("e", 320.0, 0.90, 0.39), ("f", 400.0, 0.90, 0.38)]
    groups: dict[str, list[EpisodeRecord]] = {"commcp": [], "mmfbe": []}
    for scene, area, fbe, ours in small + large:
        groups["mmfbe"].append(_ntc("mmfbe", scene, 0, fbe, area))
        groups["commcp"].append(_ntc("commcp", scene, 0, ours, area))
    grows, at_large = claims.size_claims(groups)
    assert grows.verdict == MATCHES
    assert at_large.verdict == DIFFERS  # 0.5 ± a little, not 0.6
    assert at_large.ours.startswith(f"+{statistics.fmean([0.5, 0.51, 0.52]):.3f}")
