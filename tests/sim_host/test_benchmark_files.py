"""Benchmark files: generate a small benchmark, read it back, validation, calibration pairs."""

from __future__ import annotations

import argparse
import json
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from commcp_apps import dataset as cli
from commcp_runtime import household as hh
from commcp_runtime.errors import CommCPError
from sim_host.benchmark.calibration import balance, load_pairs, scene_pairs
from sim_host.benchmark.files import load_questions, plan_split
from sim_host.benchmark.questions import generate_questions
from sim_host.benchmark.questions_check import check_question
from sim_host.world import generate_scene, load_scene


@pytest.fixture(scope="module")
def bench(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("mmeqa")
    args = argparse.Namespace(action="generate", out=str(out), test_scenes=6, calibration_scenes=3, seed=None)
    assert cli.main(args, []) == 0
    return out


def test_layout_and_round_trip(bench: Path) -> None:
    for split, n in (("test", 6), ("calibration", 3)):
        scenes = sorted((bench / split).glob("scene_???.json"))
        assert len(scenes) == n
        for path in scenes:
            scene = load_scene(path)
            questions = load_questions(path.with_name(path.stem + ".questions.json"))
            assert len(questions) == 12
            for spec, letter in questions:
                check_question(scene, spec, letter)
    summary = json.loads((bench / "summary.json").read_text())
    assert summary["splits"]["test"]["area_buckets_m2"] == {"<150": 2, "150-250": 2, ">=250": 2}
    assert sum(summary["splits"]["test"]["question_types"].values()) == 72
    assert (bench / "summary.md").read_text().startswith("# MM-EQA benchmark")


def test_summary_command(bench: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(argparse.Namespace(action="summary", out=str(bench)), []) == 0
    assert "test: 6 scenes, 72 questions" in capsys.readouterr().out
    with pytest.raises(CommCPError):
        cli.main(argparse.Namespace(action="summary", out=str(bench / "nowhere")), [])


def test_deterministic_generation(bench: Path, tmp_path: Path) -> None:
    args = argparse.Namespace(action="generate", out=str(tmp_path), test_scenes=6, calibration_scenes=3, seed=2024)
    cli.main(args, [])
    files = sorted(p.relative_to(bench) for p in bench.glob("*/*.json"))
    assert len(files) == 6 * 2 + 3 * 2 + 1
    for name in files:
        assert (tmp_path / name).read_bytes() == (bench / name).read_bytes()


def test_plan_thirds_and_disjoint_seeds() -> None:
    classes, seeds = plan_split(70, 2024, 0)
    assert sorted(Counter(classes).values()) == [23, 23, 24]
    _, cal = plan_split(20, 2024, 1)
    test_seeds = {next(seeds) for _ in range(80)}
    assert len(test_seeds) == 80 and not test_seeds & {next(cal) for _ in range(30)}


@pytest.mark.parametrize(
    "mutate",
    [
        lambda d: d["questions"][0].update(answer="E"),
        lambda d: d["questions"][0].update(choices=["Yes", "yes"]),
        lambda d: d["questions"][0].update(qtype="colour"),
        lambda d: d["questions"][0].pop("text"),
        lambda d: d.update(format="other"),
        lambda d: d["questions"].append(d["questions"][0]),
    ],
)
def test_bad_question_files(bench: Path, tmp_path: Path, mutate: object) -> None:
    data = json.loads((bench / "test" / "scene_000.questions.json").read_text())
    mutate(data)  # type: ignore[operator]
    bad = tmp_path / "bad.questions.json"
    bad.write_text(json.dumps(data))
    with pytest.raises(CommCPError, match=r"bad\.questions\.json"):
        load_questions(bad)
    bad.write_text("{not json")
    with pytest.raises(CommCPError, match=r"bad\.questions\.json"):
        load_questions(bad)


def test_pairs_file(bench: Path, tmp_path: Path) -> None:
    pairs = load_pairs(bench / "calibration" / "pairs.json")
    counts = Counter(p.option for p in pairs)
    assert len(counts) == 4 and len(set(counts.values())) == 1 and counts["A"] > 10
    bad = tmp_path / "pairs.json"
    data = json.loads((bench / "calibration" / "pairs.json").read_text())
    data["pairs"][0]["option"] = "Z"
    bad.write_text(json.dumps(data))
    with pytest.raises(CommCPError, match="pairs"):
        load_pairs(bad)


def test_pair_labels_follow_the_rule() -> None:
    for seed in range(4):
        scene = generate_scene(300 + seed)
        rng = np.random.default_rng(seed)
        pairs = balance(scene_pairs(scene, generate_questions(scene, rng), rng), rng)
        assert pairs
        for p in pairs:
            rooms = {o.room for o in scene.objects if o.category == p.target_category}
            assert hh.relation(p.observed_category, p.target_category) == p.option
            if p.option == "B":
                assert p.observed_room in rooms
            if p.option == "C":
                assert p.observed_room not in rooms
            if p.observed_id:
                obj = scene.object(p.observed_id)
                assert (obj.category, obj.room) == (p.observed_category, p.observed_room)
            else:
                assert p.option == "D"
