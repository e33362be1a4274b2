"""Metrics, plan and record helpers on hand-made records (no processes)."""

from __future__ import annotations

import dataclasses
import math
import statistics
from pathlib import Path

import numpy as np
import pytest

from commcp_apps.evaluation import analysis, metrics
from commcp_apps.evaluation.oracle_tour import arrival_times, greedy_order, tour_length, two_opt
from commcp_apps.evaluation.plan import PlanSpec, build_plan, run_suffix
from commcp_apps.evaluation.records import EpisodeRecord, Provenance, RecordConfig, RecordFile
from commcp_runtime.errors import CommCPError


def rec(
    method: str,
    scene: str,
    seed: int,
    times: list[tuple[float, bool]],
    *,
    t_max: float = 100.0,
    area: float = 100.0,
    ntc: float = 0.5,
    robots: int = 2,
    rate: float = 1.0,
    suffix: str = "",
    messages: tuple[int, ...] = (1, 2),
    qtypes: tuple[str, ...] = (),
    provenance: Provenance | None = None,
    backend: str = "llm=oracle:oracle vlm=oracle:oracle",
) -> EpisodeRecord:
    questions = [{"qid": f"q{i}", "time_answered": t, "correct": ok} for i, (t, ok) in enumerate(times)]
    for q, kind in zip(questions, qtypes, strict=False):
        q["qtype"] = kind
    result = {
        "method": method,
        "t_max": t_max,
        "area_m2": area,
        "ntc": ntc,
        "completion_time": ntc * t_max,
        "success_rate": sum(ok for _, ok in times) / len(times),
        "questions": questions,
        "robots": [{"messages_sent": n} for n in messages],
        "backend": backend,
    }
    config = {"scene": {"path": scene}, "seed": seed, "robots": {"count": robots}, "time": {"message_rate": rate}}
    return EpisodeRecord(
        f"b-{method}-{scene}-s{seed}{suffix}",
        "ok",
        config=RecordConfig(config),
        provenance=provenance or Provenance(),
        result=result,
    )


def test_sr_at_counts_correct_answers_by_tau() -> None:
    r = rec("commcp", "a", 0, [(10.0, True), (50.0, True), (30.0, False), (-1.0, False)]).summary
    assert metrics.sr_at(r, 0.0) == 0.0
    assert metrics.sr_at(r, 0.1) == 0.25  # t = 10 s <= 0.1 * 100 s
    assert metrics.sr_at(r, 0.4) == 0.25  # the wrong answer at 30 s does not count
    assert metrics.sr_at(r, 0.5) == 0.5
    assert metrics.sr_at(r, 1.0) == 0.5


def test_curve_is_the_mean_and_band_its_95_percent_confidence_interval() -> None:
    a = rec("commcp", "a", 0, [(10.0, True), (90.0, False)])
    b = rec("commcp", "a", 1, [(10.0, True), (20.0, True)])
    taus = (0.05, 0.15, 0.25)
    assert metrics.sr_curve([a.summary, b.summary], taus) == [0.0, 0.5, 0.75]
    band = metrics.sr_band([a, b], taus)
    assert band.mean == [0.0, 0.5, 0.75]
    half = 12.7062 * statistics.stdev([0.5, 1.0]) / math.sqrt(2)  # SR(0.25) is 0.5 and 1.0; t at 1 d.o.f.
    assert band.low == pytest.approx([0.0, 0.5, 0.75 - half], rel=1e-4)
    assert band.high == pytest.approx([0.0, 0.5, 0.75 + half], rel=1e-4)
    assert band.n == 2
    assert metrics.sr_band([a], taus).low == metrics.sr_curve([a.summary], taus)  # one episode: no band


def test_t_quantile_matches_the_tables() -> None:
    # Student's t, two-sided 95 %, at n - 1 degrees of freedom (any statistics table).
    table = {2: 12.706, 3: 4.303, 4: 3.182, 5: 2.776, 10: 2.262, 20: 2.093, 31: 2.042, 121: 1.980}
    for n, quantile in table.items():
        assert metrics.t95(n) == pytest.approx(quantile, abs=5e-4)
    assert math.isnan(metrics.t95(1))
    assert metrics.t95(100_000) == pytest.approx(metrics.Z95, abs=1e-4)


def test_band_at_three_episodes_is_the_t_interval() -> None:
    """At n = 3 the band is 4.303 / 1.96 (2.2 times) wider than the normal interval."""
    runs = [rec("commcp", "a", s, [(10.0, ok), (20.0, True)]) for s, ok in enumerate((True, False, False))]
    band = metrics.sr_band(runs, (0.15,))
    se = statistics.stdev([1.0, 0.5, 0.5]) / math.sqrt(3)
    assert band.high[0] - band.mean[0] == pytest.approx(4.3027 * se, rel=1e-4)
    assert (band.high[0] - band.mean[0]) / (metrics.Z95 * se) == pytest.approx(4.3027 / 1.96, rel=1e-3)
    assert band.n == 3


def test_buckets_follow_the_paper() -> None:
    assert [metrics.bucket_of(x) for x in (10.0, 149.9, 150.0, 249.9, 250.0, 900.0)] == [
        "<150 m²",
        "<150 m²",
        "150–250 m²",
        "150–250 m²",
        ">=250 m²",
        ">=250 m²",
    ]


def test_ntc_advantage_is_paired_per_bucket() -> None:
    ours = [
        rec("commcp", "a", 0, [(1.0, True)], area=100.0, ntc=0.2),
        rec("commcp", "b", 0, [(1.0, True)], area=300.0, ntc=0.3),
        rec("commcp", "c", 0, [(1.0, True)], area=300.0, ntc=0.1),
    ]
    base = [
        rec("mmfbe", "a", 0, [(1.0, True)], area=100.0, ntc=0.5),
        rec("mmfbe", "b", 0, [(1.0, True)], area=300.0, ntc=0.9),
    ]  # no pair for scene c
    adv = metrics.ntc_advantage(ours, base)
    assert adv["<150 m²"].mean == pytest.approx(0.3) and adv["<150 m²"].n == 1
    assert adv[">=250 m²"].mean == pytest.approx(0.6) and adv[">=250 m²"].n == 1
    assert math.isnan(adv[">=250 m²"].se)  # one pair: no standard error
    assert "150–250 m²" not in adv


def test_summary_values() -> None:
    s = metrics.summarize(
        [
            rec("commcp", "a", 0, [(30.0, True), (90.0, True)], ntc=0.9, messages=(3, 4)),
            rec("commcp", "b", 0, [(10.0, False), (20.0, True)], ntc=0.2, messages=(0, 1)),
        ]
    )
    assert (s.episodes, s.sr_04, s.sr_08, s.final_sr) == (2, 0.5, 0.5, 0.75)
    assert s.messages == 4.0
    assert s.completion_s == pytest.approx(55.0)


def test_selections_keep_common_pairs_and_variants_apart() -> None:
    records = [
        rec("commcp", "a", 0, [(1.0, True)]),
        rec("commcp", "b", 0, [(1.0, True)]),
        rec("mmfbe", "a", 0, [(1.0, True)]),
        rec("commcp", "a", 0, [(1.0, True)], rate=2.0, suffix="-mr2"),
        rec("commcp", "a", 0, [(1.0, True)], robots=3, suffix="-n3"),
    ]
    main = analysis.main_setting(records)
    assert {k: len(v) for k, v in main.items()} == {"commcp": 1, "mmfbe": 1}  # scene b: commcp only
    sweep = analysis.rate_sweep(records)
    assert list(sweep) == ["commcp"] and sorted(sweep["commcp"]) == [1.0, 2.0]
    assert all(len(v) == 1 for v in sweep["commcp"].values())
    teams = analysis.team_sizes(records)
    assert sorted(teams["commcp"]) == [2, 3]


def test_run_ids_distinguish_settings_and_are_key_chunks(tmp_path: Path) -> None:
    for i in range(2):
        (tmp_path / f"scene_00{i}.json").write_text("{}")
        (tmp_path / f"scene_00{i}.questions.json").write_text("{}")
    plan = build_plan(PlanSpec(("commcp", "mmfbe"), tmp_path, 3, 2, None, ("time.message_rate=0.25",)))
    assert len(plan) == 8 and len({e.run_id for e in plan}) == 8
    assert plan[0].run_id == "b-commcp-scene000-s0-n3-mr0.25"
    assert [e.seed for e in plan[:4]] == [0, 0, 0, 0]  # seed outermost
    assert run_suffix(2, ()) == "" and run_suffix(2, ("agent.eps2=0.2",)).startswith("-x")
    with pytest.raises(CommCPError):
        build_plan(PlanSpec(("commcp",), tmp_path, 2, 1, None, ("seed=3",)))


def test_record_file_latest_wins_and_skips_torn_lines(tmp_path: Path) -> None:
    f = RecordFile(tmp_path / "episodes.jsonl")
    f.append(EpisodeRecord("x", "failed"))
    f.append(EpisodeRecord("y", "ok"))
    with f.path.open("a") as fh:
        fh.write('{"run_id": "z", "sta')
    assert f.done() == {"y"}
    f.append(EpisodeRecord("x", "ok"))
    assert f.done() == {"x", "y"}
    assert f.latest()["x"] == EpisodeRecord("x", "ok")


def test_a_record_reads_back_as_it_was_written(tmp_path: Path) -> None:
    """The JSON line holds the record's fields under their names; reading it gives the record back."""
    f = RecordFile(tmp_path / "episodes.jsonl")
    r = dataclasses.replace(
        rec("commcp", "a", 0, [(1.0, True)], provenance=Provenance(git="abc", platform={"cpu": "x"})),
        error="",
        wall_s=1.5,
        restarts={"r0": 1},
        chaos_kills=["r0"],
    )
    f.append(r)
    line = f.path.read_text().splitlines()[-1]
    assert line.startswith('{"chaos_kills": ["r0"], "config": {"robots": {"count": 2}, ')
    assert '"provenance": {"git": "abc", "platform": {"cpu": "x"}}' in line and '"restarts": {"r0": 1}' in line
    assert f.latest() == {r.run_id: r}
    assert f.latest()[r.run_id].summary == r.summary


def test_tour_ordering_helpers() -> None:
    # start 0 at x=0; points at x = 5, 1, 3 on a line
    xs = np.array([0.0, 5.0, 1.0, 3.0])
    dist = np.abs(xs[:, None] - xs[None, :])
    order = two_opt(greedy_order(dist), dist)
    assert order == [2, 3, 1] and tour_length(order, dist) == 5.0
    assert arrival_times(order, dist, 0.5) == {2: 2.0, 3: 6.0, 1: 10.0}
    bad = [1, 2, 3]
    assert tour_length(two_opt(bad, dist), dist) <= tour_length(bad, dist)


def test_accuracy_by_qtype() -> None:
    r = rec("commcp", "a", 0, [(1.0, True), (2.0, False), (3.0, True)], qtypes=("counting", "counting", "state"))
    assert metrics.accuracy_by_qtype([r]) == {"counting": 0.5, "state": 1.0}


def test_the_same_scene_under_two_paths_is_one_pair() -> None:
    """A resumed run may name the data directory differently: the scene file's hash pairs them."""
    a = rec("commcp", "/abs/data/test/scene_001.json", 0, [(10.0, True)], provenance=Provenance(scene_sha256="abc"))
    b = rec("mmfbe", "data/test/scene_001.json", 0, [(20.0, True)], provenance=Provenance(scene_sha256="abc"))
    other = rec("mmfbe", "data/test/scene_002.json", 0, [(20.0, True)], provenance=Provenance(scene_sha256="def"))
    assert metrics.pair_key(a) == metrics.pair_key(b) != metrics.pair_key(other)
    assert len(metrics.common_pairs([[a], [b, other]])) == 1
    a = dataclasses.replace(a, provenance=Provenance())
    assert metrics.pair_key(a) != metrics.pair_key(b)  # without a hash, the path is all there is
