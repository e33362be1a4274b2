"""Benchmark files from a folder of mesh scenes (``commcp dataset generate --source mesh``).

Every directory under ``--scenes DIR`` holding one ``*.semantic.glb`` (the HM3D-Semantics
layout; ``DIR`` itself when it is one) is a scene; in name order the first
``--test-scenes`` go to ``test/``, the next ``--calibration-scenes`` to ``calibration/``.
Per scene ``k`` of a split::

    <split>/scene_k.mesh.json             a pointer: {"format": "commcp-mesh-scene/1",
                                          "scene_id", "path" (the scene directory), "area_m2", ...}
    <split>/scene_k.mesh.questions.json   its questions, as for generated scenes
    calibration/pairs.json                the calibration pairs of the calibration scenes

A run uses one with ``--scene.source=mesh --scene.path=<split>/scene_k.mesh.json``: the
pointer names the scene directory, and the questions file beside it is used instead of
generating questions. A scene's questions come from ``default_rng([crc32(scene_id),
QUESTION_STREAM])`` and its pairs from ``default_rng([crc32(scene_id), PAIR_STREAM])``.
A scene about which fewer than 12 questions can be asked is reported and skipped.
"""

from __future__ import annotations

import json
import zlib
from pathlib import Path

import numpy as np

from commcp_runtime.errors import CommCPError
from commcp_runtime.files import write_atomic
from sim_host.benchmark.calibration import CalibrationPair, balance, save_pairs, scene_pairs
from sim_host.benchmark.files import BALANCE_STREAM, PAIR_STREAM, QUESTION_STREAM, Progress, save_questions
from sim_host.benchmark.questions import generate_questions
from sim_host.hm3d import MESH_SCENE_FORMAT
from sim_host.mesh_world import mesh_world


def scene_dirs(root: Path) -> list[Path]:
    """The scene directories under ``root`` (``root`` itself when it is one), by name."""
    if not root.is_dir():
        raise CommCPError(f"{root}: no such directory of mesh scenes")
    if len(list(root.glob("*.semantic.glb"))) == 1:
        return [root]
    found = sorted({p.parent for p in root.rglob("*.semantic.glb")})
    if not found:
        raise CommCPError(f"{root}: no scene directories (with a *.semantic.glb) under it")
    return found


def write_mesh_splits(out: Path, root: Path, test: int, calibration: int, seed: int, progress: Progress) -> None:
    """Questions (and calibration pairs) for the scenes under ``root``, into ``out``."""
    dirs = scene_dirs(root)
    if test + calibration > len(dirs):
        raise CommCPError(f"{root}: {len(dirs)} scene directories, {test} test + {calibration} calibration wanted")
    plan = {"test": dirs[:test], "calibration": dirs[test : test + calibration]}
    for split, chosen in plan.items():
        if not chosen:
            continue
        folder = out / split
        folder.mkdir(parents=True, exist_ok=True)
        pairs: list[CalibrationPair] = []
        written = 0
        for scene_dir in chosen:
            made = _scene_files(folder, f"scene_{written:03d}", scene_dir, split, progress)
            if made is not None:
                pairs += made
                written += 1
        if split == "calibration":
            save_pairs(balance(pairs, np.random.default_rng([seed, BALANCE_STREAM])), folder / "pairs.json")


def _scene_files(
    folder: Path, name: str, scene_dir: Path, split: str, progress: Progress
) -> list[CalibrationPair] | None:
    """Write one scene's pointer and questions; its calibration pairs (None: skipped)."""
    model = mesh_world(scene_dir)
    scene = model.scene
    stream = zlib.crc32(scene.scene_id.encode())
    try:
        questions = generate_questions(scene, np.random.default_rng([stream, QUESTION_STREAM]))
    except CommCPError as exc:
        progress(f"{scene_dir}: {exc}; skipped")
        return None
    pointer = {
        "format": MESH_SCENE_FORMAT,
        "scene_id": scene.scene_id,
        "path": str(scene_dir.resolve()),
        "area_m2": model.area_m2,
        "rooms": len(scene.rooms),
        "objects": len(scene.objects),
    }
    write_atomic(folder / f"{name}.mesh.json", json.dumps(pointer, indent=1) + "\n")
    save_questions(folder / f"{name}.mesh.questions.json", scene, questions)
    progress(
        f"[{split}] {name} {scene.scene_id} {model.area_m2:.1f} m2 navigable floor, "
        f"{len(scene.objects)} objects, {len(questions)} questions"
    )
    if split != "calibration":
        return []
    return scene_pairs(scene, questions, np.random.default_rng([stream, PAIR_STREAM]))
