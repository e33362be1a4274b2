"""The benchmark summary, recomputed from the files: per split, scenes by area bucket,
questions by type, correct letters, calibration pairs by option."""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path
from typing import Any

from commcp_runtime.errors import CommCPError
from commcp_runtime.files import write_atomic
from commcp_runtime.schema.messages import LETTERS, QUESTION_TYPES
from sim_host.benchmark.calibration import OPTIONS, load_pairs
from sim_host.benchmark.files import SPLITS, load_questions
from sim_host.hm3d import read_pointer
from sim_host.world import load_scene

BUCKETS = ("<150", "150-250", ">=250")


def area_bucket(area_m2: float) -> str:
    return BUCKETS[0] if area_m2 < 150.0 else BUCKETS[1] if area_m2 < 250.0 else BUCKETS[2]


def _scene_files(folder: Path) -> list[Path]:
    return sorted(p for p in folder.glob("scene_*.json") if not p.name.endswith(".questions.json"))


def _scene_entry(path: Path) -> dict[str, Any]:
    try:
        scene = load_scene(path)
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise CommCPError(f"{path}: bad scene file: {exc}") from None
    return {
        "file": path.name,
        "scene_id": scene.scene_id,
        "seed": scene.seed,
        "area_m2": scene.area_m2,
        "rooms": len(scene.rooms),
        "objects": len(scene.objects),
    }


def _mesh_entry(path: Path) -> dict[str, Any]:
    """A mesh benchmark's scene pointer (its area: the navigable floor)."""
    read_pointer(path)  # checks the format and that the scene directory exists
    data = json.loads(path.read_text(encoding="utf-8"))
    keys = ("scene_id", "area_m2", "rooms", "objects", "path")
    if any(k not in data for k in keys):
        raise CommCPError(f"{path}: a mesh scene pointer needs {', '.join(keys)}")
    return {"file": path.name, **{k: data[k] for k in keys}}


def summarize_split(folder: Path) -> dict[str, Any]:
    scenes: list[dict[str, Any]] = []
    types: Counter[str] = Counter()
    letters: Counter[str] = Counter()
    buckets: Counter[str] = Counter()
    for path in _scene_files(folder):
        entry = _mesh_entry(path) if path.name.endswith(".mesh.json") else _scene_entry(path)
        questions = load_questions(path.with_name(path.stem + ".questions.json"), scene_id=entry["scene_id"])
        types.update(s.qtype for s, _ in questions)
        letters.update(a for _, a in questions)
        buckets[area_bucket(entry["area_m2"])] += 1
        scenes.append({**entry, "questions": len(questions)})
    out: dict[str, Any] = {
        "scenes": len(scenes),
        "questions": sum(types.values()),
        "question_types": {t: types[t] for t in QUESTION_TYPES},
        "answers": {k: letters[k] for k in LETTERS},
        "area_buckets_m2": {b: buckets[b] for b in BUCKETS},
        "scene_list": scenes,
    }
    if (folder / "pairs.json").exists():
        pairs = Counter(p.option for p in load_pairs(folder / "pairs.json"))
        out["calibration_pairs"] = {k: pairs[k] for k in OPTIONS}
    return out


def summarize(out: Path) -> dict[str, Any]:
    """The summary of benchmark directory ``out`` (every file is read and validated)."""
    if not out.is_dir():
        raise CommCPError(f"{out}: no benchmark directory")
    splits = {s: summarize_split(out / s) for s in SPLITS if (out / s).is_dir()}
    if not splits:
        raise CommCPError(f"{out}: neither test/ nor calibration/ found")
    return {"format": "commcp-benchmark-summary/1", "splits": splits}


def _row(name: str, values: dict[str, int]) -> str:
    return f"| {name} | " + " | ".join(str(v) for v in values.values()) + " |"


def render_markdown(summary: dict[str, Any]) -> str:
    lines = ["# MM-EQA benchmark", ""]
    for split, data in summary["splits"].items():
        lines += [f"## {split}: {data['scenes']} scenes, {data['questions']} questions", ""]
        for title, key in (
            ("area m2", "area_buckets_m2"),
            ("question type", "question_types"),
            ("correct letter", "answers"),
            ("pair option", "calibration_pairs"),
        ):
            if key in data:
                head = " | ".join(data[key])
                lines += [f"| {title} | {head} |", "|---" * (len(data[key]) + 1) + "|", _row("count", data[key]), ""]
    return "\n".join(lines)


def write_summary(out: Path, extra: dict[str, Any]) -> dict[str, Any]:
    summary = {**summarize(out), **extra}
    write_atomic(out / "summary.json", json.dumps(summary, indent=1) + "\n")
    write_atomic(out / "summary.md", render_markdown(summary) + "\n")
    return summary
