"""Bad scene, questions and mesh files: one line "<path>: <problem>" and exit code 2.

Each kind of bad file is checked in-process (the loaders, ``check_inputs`` and
``load_world``) and through the real CLI (``python -m commcp_apps sim ...``); the CLI
runs over every kind are in the slow lane, a few of them in the fast lane.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from commcp_runtime.config import RunConfig, load_config
from commcp_runtime.errors import CommCPError
from sim_host.benchmark.files import QUESTION_STREAM, save_questions
from sim_host.benchmark.questions import generate_questions
from sim_host.loading import check_inputs, load_world, mesh_paths, read_scene_file
from sim_host.world import generate_scene, save_scene

from ..commcp_runtime.bad_files import COMMON_KINDS, assert_one_line_error, run_commcp, write_bad
from .hm3d_scene import write_glb
from .test_mesh import ANNOTATIONS, _to_y_up, _world_z_up


def good_scene(folder: Path) -> Path:
    """A valid scene file with its questions file beside it."""
    scene = generate_scene(3, "small")
    path = save_scene(scene, folder / "scene.json")
    save_questions(
        folder / "scene.questions.json",
        scene,
        generate_questions(scene, np.random.default_rng([scene.seed, QUESTION_STREAM])),
    )
    return path


def file_config(path: Path, source: str = "file") -> RunConfig:
    return load_config(None, [f"scene.source={source}", f"scene.path={path}"])


def _set(keys: tuple[Any, ...], value: Any) -> Callable[[dict[str, Any]], None]:
    def mutate(data: dict[str, Any]) -> None:
        target = data
        for key in keys[:-1]:
            target = target[key]
        target[keys[-1]] = value

    return mutate


def _drop(key: str) -> Callable[[dict[str, Any]], None]:
    return lambda data: data.pop(key)


SCENE_SHAPES: dict[str, tuple[Callable[[dict[str, Any]], None], str]] = {
    "other-format": (_set(("format",), "commcp-scene/0"), "not a commcp-scene/1 scene file"),
    "missing-field": (_drop("rooms"), "rooms: missing"),
    "wrong-type": (_set(("rooms", 1, "rect"), [1, 2]), r"rooms[1].rect: expected a list of 4"),
    "string-for-number": (_set(("objects", 0, "position"), ["1", 2, 3]), "objects[0].position"),
    "object-for-list": (_set(("walls",), {"a": 1}), "walls: expected a list"),
    "huge-bounds": (_set(("bounds",), [0, 0, 1e6, 10]), "span more than 100 m"),
    "empty-bounds": (_set(("bounds",), [5, 0, 1, 10]), "are empty"),
    "no-rooms": (_set(("rooms",), []), "no rooms"),
    "bad-rgb": (_set(("objects", 0, "rgb"), [300, 0, 0]), "outside 0..255"),
}
SCENE_KINDS = (*COMMON_KINDS, *SCENE_SHAPES)


def bad_scene(folder: Path, kind: str) -> tuple[Path, str]:
    """A bad scene file of ``kind`` and a piece of the message it must give."""
    good = good_scene(folder)
    (folder / "scene.questions.json").unlink()
    if kind in SCENE_SHAPES:
        mutate, reason = SCENE_SHAPES[kind]
        data = json.loads(good.read_text())
        mutate(data)
        path = folder / "bad.json"
        path.write_text(json.dumps(data))
        return path, reason
    reasons = {
        "missing": "no such scene file",
        "directory": "is a directory",
        "empty": "is empty",
        "garbage-bytes": "not UTF-8",
        "text": "invalid JSON",
        "truncated": "invalid JSON",
        "json-list": "(a JSON list)",
        "nan": "NaN",
    }
    return write_bad(folder, "bad.json", kind, good.read_text()), reasons[kind]


@pytest.mark.parametrize("kind", SCENE_KINDS)
def test_a_bad_scene_file_is_one_line_naming_it(tmp_path: Path, kind: str) -> None:
    path, reason = bad_scene(tmp_path, kind)
    for load in (
        lambda: read_scene_file(path),
        lambda: check_inputs(file_config(path)),
        lambda: load_world(file_config(path)),
    ):
        with pytest.raises(CommCPError) as info:
            load()
        message = str(info.value)
        assert message.startswith(f"{path}: ") and reason in message and "\n" not in message, message


def test_a_good_scene_file_passes(tmp_path: Path) -> None:
    path = good_scene(tmp_path)
    check_inputs(file_config(path))
    world = load_world(file_config(path))
    assert world.scene == read_scene_file(path) and len(world.questions) == 6


QUESTION_SHAPES: dict[str, tuple[Callable[[dict[str, Any]], None], str]] = {
    "other-format": (_set(("format",), "x"), "not a commcp-questions/1 file"),
    "no-questions": (_set(("questions",), []), "non-empty list"),
    "bad-answer": (_set(("questions", 0, "answer"), "Z"), "questions[0]: answer 'Z'"),
    "bad-field": (_set(("questions", 1, "choices"), 7), "questions[1]"),
    "other-scene": (_set(("scene_id",), "proc-other"), "the questions are for scene 'proc-other'"),
    "unknown-evidence": (_set(("questions", 0, "evidence_ids"), [9999]), "evidence ids [9999]"),
}
QUESTION_KINDS = ("empty", "garbage-bytes", "truncated", "json-list", *QUESTION_SHAPES)


def bad_questions(folder: Path, kind: str) -> tuple[Path, Path, str]:
    """A good scene with a bad questions file beside it: (scene, questions, reason)."""
    scene = good_scene(folder)
    questions = folder / "scene.questions.json"
    good = questions.read_text()
    questions.unlink()
    if kind in QUESTION_SHAPES:
        mutate, reason = QUESTION_SHAPES[kind]
        data = json.loads(good)
        mutate(data)
        questions.write_text(json.dumps(data))
        return scene, questions, reason
    reasons = {
        "empty": "is empty",
        "garbage-bytes": "not UTF-8",
        "truncated": "invalid JSON",
        "json-list": "not a commcp-questions/1 file",
    }
    write_bad(folder, questions.name, kind, good)
    return scene, questions, reasons[kind]


@pytest.mark.parametrize("kind", QUESTION_KINDS)
def test_a_bad_questions_file_is_one_line_naming_it(tmp_path: Path, kind: str) -> None:
    scene, questions, reason = bad_questions(tmp_path, kind)
    for load in (lambda: check_inputs(file_config(scene)), lambda: load_world(file_config(scene))):
        with pytest.raises(CommCPError) as info:
            load()
        message = str(info.value)
        assert message.startswith(f"{questions}: ") and reason in message and "\n" not in message, message


MESH_KINDS = (
    "missing",
    "garbage-mesh",
    "empty-mesh",
    "not-a-mesh",
    "empty-directory",
    "no-annotations",
    "bad-annotations",
)


def bad_mesh(folder: Path, kind: str) -> tuple[Path, Path, str]:
    """(scene.path, the file the message must name, a piece of the message)."""
    mesh = folder / "m.semantic.glb"
    notes = folder / "m.semantic.txt"
    notes.write_text(ANNOTATIONS)
    if kind == "missing":
        return mesh, mesh, "no such mesh file or HM3D scene directory"
    if kind in ("garbage-mesh", "empty-mesh"):
        mesh.write_bytes(b"glTF\x02\x00\x00\x00garbage" if kind == "garbage-mesh" else b"")
        return mesh, mesh, "not a mesh file Open3D can read"
    if kind == "not-a-mesh":
        good = good_scene(folder)
        return good, good, "not a mesh file (expected .glb"
    if kind == "empty-directory":
        empty = folder / "hm3d"
        empty.mkdir()
        return empty, empty, "expected one *.semantic.glb, found 0"
    write_glb(mesh, _to_y_up(_world_z_up()))
    if kind == "no-annotations":
        notes.unlink()
        return mesh, mesh, "its annotation file m.semantic.txt is missing"
    notes.write_text("not the HM3D header\n")
    return mesh, notes, "first line must be"


@pytest.mark.parametrize("kind", MESH_KINDS)
def test_a_bad_mesh_scene_is_one_line_naming_it(tmp_path: Path, kind: str) -> None:
    path, named, reason = bad_mesh(tmp_path, kind)
    cfg = file_config(path, "mesh")
    loads = [lambda: load_world(cfg)] + ([] if kind in ("garbage-mesh", "empty-mesh") else [lambda: check_inputs(cfg)])
    for load in loads:
        with pytest.raises(CommCPError) as info:
            load()
        message = str(info.value)
        assert message.startswith(f"{named}: ") and reason in message and "\n" not in message, message


@pytest.mark.parametrize("as_directory", [False, True])
def test_a_good_mesh_scene_is_found_from_its_file_or_its_hm3d_directory(tmp_path: Path, as_directory: bool) -> None:
    mesh = tmp_path / "00001-test.semantic.glb"
    write_glb(mesh, _to_y_up(_world_z_up()))
    notes = tmp_path / "00001-test.semantic.txt"
    notes.write_text(ANNOTATIONS)
    given = tmp_path if as_directory else mesh
    assert mesh_paths(given) == (mesh, notes)
    check_inputs(file_config(given, "mesh"))


# --- the real CLI -------------------------------------------------------------------------

FAST_CLI = {
    "scene": ("missing", "garbage-bytes", "truncated", "wrong-type"),
    "questions": ("other-scene",),
    "mesh": ("garbage-mesh", "no-annotations"),
}


def _lanes(kinds: tuple[str, ...], fast: tuple[str, ...]) -> list[Any]:
    return [k if k in fast else pytest.param(k, marks=pytest.mark.slow) for k in kinds]


@pytest.mark.parametrize("kind", _lanes(SCENE_KINDS, FAST_CLI["scene"]))
def test_commcp_sim_with_a_bad_scene_file(tmp_path: Path, kind: str) -> None:
    path, reason = bad_scene(tmp_path, kind)
    line = assert_one_line_error(run_commcp("sim", "--scene.source=file", f"--scene.path={path}"), path)
    assert reason in line


@pytest.mark.parametrize("kind", _lanes(QUESTION_KINDS, FAST_CLI["questions"]))
def test_commcp_sim_with_a_bad_questions_file(tmp_path: Path, kind: str) -> None:
    scene, questions, reason = bad_questions(tmp_path, kind)
    line = assert_one_line_error(run_commcp("sim", "--scene.source=file", f"--scene.path={scene}"), questions)
    assert reason in line


@pytest.mark.parametrize("kind", _lanes(MESH_KINDS, FAST_CLI["mesh"]))
def test_commcp_sim_with_a_bad_mesh_scene(tmp_path: Path, kind: str) -> None:
    path, named, reason = bad_mesh(tmp_path, kind)
    line = assert_one_line_error(run_commcp("sim", "--scene.source=mesh", f"--scene.path={path}"), named)
    assert reason in line
