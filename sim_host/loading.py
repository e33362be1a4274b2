"""Building a run's world from its config: the scene, its questions, the robots' starts.

Every file a user can point at is checked here before it is used: a scene file
(``scene.source = "file"``), the questions file next to it, a mesh scene and its
annotations (``scene.source = "mesh"``). A bad one raises a :class:`CommCPError` of the form
``"<path>: <problem>"``, which every ``commcp`` command prints as one line (exit code 2).
:func:`check_inputs` runs the cheap part of these checks without building the world, so a
launcher can refuse a run before it starts any process.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from commcp_runtime.config import RunConfig
from commcp_runtime.errors import CommCPError
from commcp_runtime.geometry import Pose2D
from commcp_runtime.inputs import read_json_file
from commcp_runtime.schema import QuestionSpec
from sim_host.navigation import NavGrid
from sim_host.world import Scene, generate_scene
from sim_host.world.io import FORMAT as SCENE_FORMAT
from sim_host.world.io import scene_from_dict

# A scene's bounds may span at most this much along x and along y: the navigation grid has
# 0.1 m cells, so 100 m is a 1000 x 1000 grid (HM3D's houses are far smaller).
MAX_EXTENT_M = 100.0


@dataclass(frozen=True)
class World:
    scene: Scene
    nav: NavGrid
    questions: list[tuple[QuestionSpec, str]]
    starts: dict[str, Pose2D]


def robot_ids(count: int) -> list[str]:
    return [f"r{i}" for i in range(count)]


def load_world(cfg: RunConfig) -> World:
    scene = _scene(cfg)
    nav = NavGrid(scene)
    rids = robot_ids(cfg.robots.count)
    pool = _question_pool(cfg, scene)
    questions = assign_owners(pool, rids, cfg.robots.questions_per_robot)
    # Start poses belong to the scene, as in the paper's benchmark: the run's seed varies
    # only the methods' own random choices (so a deterministic method, MMFBE, gives one
    # result per scene whatever the seed).
    rng = np.random.default_rng([scene.seed, 1])
    try:
        poses = nav.sample_free_poses(rng, len(rids), min_separation_m=2.0)
    except ValueError as exc:  # no free floor cell at all
        raise CommCPError(f"{cfg.scene.path or 'the procedural scene'}: {exc}") from None
    starts = dict(zip(rids, poses, strict=True))
    return World(scene, nav, questions, starts)


def check_inputs(cfg: RunConfig) -> None:
    """The cheap checks of the run's input files (raises CommCPError "<path>: <problem>").

    A scene file and its questions are read and checked in full (JSON, milliseconds); a
    mesh scene's files must exist and its annotations parse, the mesh itself is read only
    by :func:`load_world`.
    """
    source = cfg.scene
    if source.source == "file":
        scene = read_scene_file(source.path)
        questions = questions_path(source.path)
        if questions.exists():
            read_questions_file(questions, scene)
    elif source.source == "mesh":
        from sim_host.mesh import read_annotations

        _, notes = mesh_paths(source.path)
        read_annotations(notes)


def _scene(cfg: RunConfig) -> Scene:
    source = cfg.scene
    if source.source == "procedural":
        return generate_scene(source.seed, size_class=source.size)
    if source.source == "file":
        return read_scene_file(source.path)
    from sim_host.mesh import load_mesh_scene  # open3d mesh IO only when asked for

    mesh, notes = mesh_paths(source.path)
    scene = load_mesh_scene(mesh, notes).scene
    problem = _scene_problem(scene)
    if problem:
        raise CommCPError(f"{mesh}: {problem}")
    return scene


def _question_pool(cfg: RunConfig, scene: Scene) -> list[tuple[QuestionSpec, str]]:
    from sim_host.benchmark.questions import generate_questions

    if cfg.scene.source == "file":
        path = questions_path(cfg.scene.path)
        if path.exists():
            return read_questions_file(path, scene)
    return generate_questions(scene, np.random.default_rng([cfg.scene.seed, 7]))


def assign_owners(
    pool: list[tuple[QuestionSpec, str]], rids: list[str], per_robot: int
) -> list[tuple[QuestionSpec, str]]:
    """The first ``per_robot * len(rids)`` questions, dealt round-robin to the robots."""
    need = per_robot * len(rids)
    if len(pool) < need:
        raise CommCPError(f"the scene has {len(pool)} questions; {len(rids)} robots x {per_robot} need {need}")
    out = []
    for i, (q, letter) in enumerate(pool[:need]):
        owner = rids[i % len(rids)]
        out.append((dataclasses.replace(q, qid=f"q{i}", owner=owner), letter))
    return out


# --- scene files --------------------------------------------------------------------------


def read_scene_file(path: str | Path) -> Scene:
    """A ``commcp-scene/1`` scene file, checked field by field and for sanity."""
    data = read_json_file(path, "scene")
    if not isinstance(data, dict) or data.get("format") != SCENE_FORMAT:
        found = f"format {data.get('format')!r}" if isinstance(data, dict) else f"a JSON {type(data).__name__}"
        raise CommCPError(f"{path}: not a {SCENE_FORMAT} scene file ({found})")
    problem = _shape_problem(data, _SCENE_SHAPE, "")
    if problem is None:
        scene = scene_from_dict(data)
        problem = _scene_problem(scene)
    if problem:
        raise CommCPError(f"{path}: {problem}")
    return scene


# The fields a scene file must have, as _shape_problem reads them: a type; "num" (a finite
# number); ("num", n) / ("int", n) / (str, n): a list of n of them; [shape]: a list of shapes;
# a dict: an object with at least these keys.
_NUM = "num"
_SCENE_SHAPE: dict[str, Any] = {
    "scene_id": str,
    "seed": int,
    "bounds": (_NUM, 4),
    "wall_height": _NUM,
    "rooms": [{"name": str, "type": str, "rect": (_NUM, 4)}],
    "walls": [{"start": (_NUM, 2), "end": (_NUM, 2), "gaps": [(_NUM, 2)]}],
    "doors": [{"center": (_NUM, 2), "width": _NUM, "along_x": bool, "rooms": (str, 2), "state": str}],
    "objects": [
        {
            "id": int,
            "category": str,
            "colour": str,
            "rgb": (int, 3),
            "position": (_NUM, 3),
            "size": (_NUM, 3),
            "yaw": _NUM,
            "room": str,
            "state": str,
            "host": int,
        }
    ],
}


def _shape_problem(value: Any, shape: Any, where: str) -> str | None:
    """Why ``value`` does not have ``shape`` (naming the field), or None."""
    if isinstance(shape, dict):
        if not isinstance(value, dict):
            return f"{where or 'scene'}: expected an object, got {_kind(value)}"
        for key, sub in shape.items():
            if key not in value:
                return f"{where + '.' if where else ''}{key}: missing"
            problem = _shape_problem(value[key], sub, f"{where + '.' if where else ''}{key}")
            if problem:
                return problem
        return None
    if isinstance(shape, list):
        if not isinstance(value, list):
            return f"{where}: expected a list, got {_kind(value)}"
        for i, item in enumerate(value):
            problem = _shape_problem(item, shape[0], f"{where}[{i}]")
            if problem:
                return problem
        return None
    if isinstance(shape, tuple):
        item, count = shape
        if not isinstance(value, list) or len(value) != count or any(not _is(v, item) for v in value):
            return f"{where}: expected a list of {count} {_name(item)}s, got {_short(value)}"
        return None
    if not _is(value, shape):
        return f"{where}: expected {_name(shape)}, got {_short(value)}"
    return None


def _is(value: Any, kind: Any) -> bool:
    if kind == _NUM:
        return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
    if kind is int:
        return isinstance(value, int) and not isinstance(value, bool)
    return isinstance(value, kind)


def _name(kind: Any) -> str:
    return {_NUM: "finite number", int: "integer", str: "string", bool: "boolean"}.get(kind, str(kind))


def _kind(value: Any) -> str:
    return "null" if value is None else f"a {type(value).__name__}"


def _short(value: Any) -> str:
    text = json.dumps(value)
    return text if len(text) <= 40 else text[:37] + "..."


def _scene_problem(scene: Scene) -> str | None:
    """What makes a well-formed scene unusable, or None."""
    x0, y0, x1, y1 = scene.bounds
    if not (x1 > x0 and y1 > y0):
        return f"bounds {list(scene.bounds)} are empty (need x0 < x1 and y0 < y1)"
    if max(x1 - x0, y1 - y0) > MAX_EXTENT_M:
        return f"bounds {list(scene.bounds)} span more than {MAX_EXTENT_M:.0f} m"
    if not scene.rooms:
        return "the scene has no rooms"
    for room in scene.rooms:
        rx0, ry0, rx1, ry1 = room.rect
        if not (rx1 > rx0 and ry1 > ry0):
            return f"room {room.name!r}: rect {list(room.rect)} is empty"
    ids = [o.instance_id for o in scene.objects]
    if any(i < 1 for i in ids) or len(set(ids)) != len(ids):
        return "object ids must be distinct integers >= 1"
    for obj in scene.objects:
        if any(not 0 <= c <= 255 for c in obj.rgb):
            return f"object {obj.instance_id}: rgb {list(obj.rgb)} outside 0..255"
        if any(s <= 0 for s in obj.size):
            return f"object {obj.instance_id}: size {list(obj.size)} must be positive"
    if not scene.wall_height > 0:
        return f"wall_height {scene.wall_height} must be > 0"
    return None


# --- questions files ----------------------------------------------------------------------


def questions_path(scene_path: str | Path) -> Path:
    """The questions file that goes with a scene file: ``x.json`` -> ``x.questions.json``."""
    return Path(scene_path).with_suffix(".questions.json")


def read_questions_file(path: str | Path, scene: Scene) -> list[tuple[QuestionSpec, str]]:
    """A questions file, checked on its own and against the scene it goes with."""
    from sim_host.benchmark.files import load_questions

    questions = load_questions(path, scene_id=scene.scene_id)
    known = {o.instance_id for o in scene.objects}
    for spec, _ in questions:
        missing = sorted(set(spec.evidence_ids) - known)
        if missing:
            raise CommCPError(
                f"{path}: question {spec.qid}: evidence ids {missing} are not objects of scene {scene.scene_id}"
            )
    return questions


# --- mesh scenes --------------------------------------------------------------------------


def mesh_paths(path: str | Path) -> tuple[Path, Path]:
    """``(mesh, annotations)`` of ``scene.path`` for a mesh scene: a mesh file with its
    ``.txt`` annotations beside it (``x.semantic.glb`` -> ``x.semantic.txt``), or an HM3D
    scene directory holding one ``*.semantic.glb`` and its ``.txt``."""
    from sim_host.mesh import MESH_SUFFIXES, hm3d_paths

    given = Path(path)
    if given.is_dir():
        return hm3d_paths(given)
    if not given.exists():
        raise CommCPError(f"{path}: no such mesh file or HM3D scene directory")
    if given.suffix.lower() not in MESH_SUFFIXES:
        raise CommCPError(f"{path}: not a mesh file (expected {', '.join(MESH_SUFFIXES)})")
    notes = given.with_suffix(".txt")
    if not notes.is_file():
        raise CommCPError(f"{path}: its annotation file {notes.name} is missing (expected beside the mesh)")
    return given, notes
