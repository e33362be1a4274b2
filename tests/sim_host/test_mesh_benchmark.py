"""``commcp dataset generate --source mesh --scenes DIR``: question, calibration and summary
files from a folder of HM3D-layout scene directories, and runs that use them."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import pytest

from commcp_apps.dataset import main
from commcp_runtime.config import load_config
from commcp_runtime.errors import CommCPError
from sim_host.benchmark.calibration import OPTIONS, load_pairs
from sim_host.benchmark.files import load_questions
from sim_host.hm3d import is_structural
from sim_host.loading import check_inputs, load_world

from . import hm3d_scene as hs


def _args(out: Path, scenes: Path | str, **kw: object) -> argparse.Namespace:
    base = {
        "action": "generate",
        "out": str(out),
        "source": "mesh",
        "scenes": str(scenes) if scenes else "",
        "seed": None,
    }
    return argparse.Namespace(**{"test_scenes": None, "calibration_scenes": None, **base, **kw})


@pytest.fixture(scope="module")
def bench(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("scenes")
    for i, name in enumerate(("SceneAAA", "SceneBBB", "SceneCCC", "SceneDDD", "SceneEEE")):
        hs.write_scene_dir(root, scene_id=name, number=800 + i)
    out = tmp_path_factory.mktemp("bench")
    assert main(_args(out, root), []) == 0
    return root, out


def test_splits_questions_and_pairs(bench: tuple[Path, Path]) -> None:
    _, out = bench
    assert sorted(p.name for p in (out / "test").glob("*.mesh.json")) == [f"scene_00{i}.mesh.json" for i in range(4)]
    assert [p.name for p in (out / "calibration").glob("*.mesh.json")] == ["scene_000.mesh.json"]
    pointer = json.loads((out / "calibration" / "scene_000.mesh.json").read_text())
    assert pointer["scene_id"] == "SceneEEE" and Path(pointer["path"]).name == "00804-SceneEEE"
    for path in (out / "test").glob("*.mesh.questions.json"):
        questions = load_questions(path)
        assert len(questions) == 12
        assert not any(is_structural(c) for spec, _ in questions for c in spec.target_categories)
    pairs = load_pairs(out / "calibration" / "pairs.json")
    counts = {k: sum(p.option == k for p in pairs) for k in OPTIONS}
    assert len(set(counts.values())) == 1 and counts["A"] > 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["splits"]["test"]["scenes"] == 4 and summary["splits"]["test"]["questions"] == 48
    assert summary["source"] == "mesh"
    entry = summary["splits"]["test"]["scene_list"][0]
    assert abs(entry["area_m2"] - hs.footprint_area()) <= hs.obstacle_perimeter() * 0.1


def test_a_run_on_a_pointer_uses_its_questions(bench: tuple[Path, Path]) -> None:
    _, out = bench
    pointer = out / "test" / "scene_002.mesh.json"
    cfg = load_config(None, ["scene.source=mesh", f"scene.path={pointer}", "robots.count=2"])
    check_inputs(cfg)
    world = load_world(cfg)
    stored = load_questions(out / "test" / "scene_002.mesh.questions.json")
    assert world.scene.scene_id == "SceneCCC"
    assert [(q.text, a) for q, a in world.questions] == [(q.text, a) for q, a in stored[:6]]


def test_bad_requests(tmp_path: Path, bench: tuple[Path, Path]) -> None:
    root, _ = bench
    with pytest.raises(CommCPError, match="6 test"):
        main(_args(tmp_path / "o", root, test_scenes=6, calibration_scenes=0), [])
    with pytest.raises(CommCPError, match="no scene directories"):
        main(_args(tmp_path / "o", tmp_path), [])
    with pytest.raises(CommCPError, match="needs --scenes"):
        main(_args(tmp_path / "o", ""), [])


def test_the_bench_plans_mesh_episodes(bench: tuple[Path, Path], tmp_path: Path) -> None:
    from commcp_apps.evaluation.plan import PlanSpec, build_plan

    _, out = bench
    plan = build_plan(PlanSpec(("mmfbe",), out / "test", 2, 1, 2, ()))
    assert [e.run_id for e in plan] == ["b-mmfbe-scene000-s0", "b-mmfbe-scene001-s0"]
    cfg = plan[1].config(tmp_path / "r.json")
    assert cfg.scene.source == "mesh" and cfg.scene.source_path().endswith("scene_001.mesh.json")
