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
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from commcp_runtime.config import RunConfig
from commcp_runtime.config.variants import FileScene, MeshScene, ProceduralScene, SceneConfig
from commcp_runtime.errors import CommCPError
from commcp_runtime.geometry import Pose2D
from commcp_runtime.inputs import read_json_file
from commcp_runtime.schema import GroundedQuestion
from sim_host.hm3d import mesh_paths as mesh_paths
from sim_host.sources import Navigation, WorldModel, box_world
from sim_host.world import Scene, generate_scene
from sim_host.world.io import FORMAT as SCENE_FORMAT
from sim_host.world.io import scene_from_dict

# A scene's bounds may span at most this much along x and along y: the navigation grid has
# 0.1 m cells, so 100 m is a 1000 x 1000 grid (HM3D's houses are far smaller).
MAX_EXTENT_M = 100.0


@dataclass(frozen=True)
class World:
    """A run's world (:class:`WorldModel`, from its source) with the questions and starts."""

    model: WorldModel
    questions: list[tuple[GroundedQuestion, str]]
    starts: dict[str, Pose2D]

    @property
    def scene(self) -> Scene:
        return self.model.scene

    @property
    def nav(self) -> Navigation:
        return self.model.nav

    @property
    def area_m2(self) -> float:
        return self.model.area_m2

    def summary(self) -> str:
        """``scene ID (AREA m², N objects), R robots, Q questions``: the sim's first line."""
        scene = self.scene
        return (
            f"scene {scene.scene_id} ({self.area_m2:.0f} m², {len(scene.objects)} objects), "
            f"{len(self.starts)} robots, {len(self.questions)} questions"
        )


def robot_ids(count: int) -> list[str]:
    return [f"r{i}" for i in range(count)]


def load_world(cfg: RunConfig) -> World:
    model = build_world(cfg.scene)
    scene, nav = model.scene, model.nav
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
        raise CommCPError(f"{cfg.scene.source_path() or f'the {cfg.scene.source} scene'}: {exc}") from None
    starts = dict(zip(rids, poses, strict=True))
    return World(model, questions, starts)


# --- world sources ------------------------------------------------------------------------


def _procedural(source: ProceduralScene) -> WorldModel:
    return box_world("procedural", generate_scene(source.seed, size_class=source.size))


def _file(source: FileScene) -> WorldModel:
    return box_world("file", read_scene_file(source.path))


def _mesh(source: MeshScene) -> WorldModel:
    from sim_host.mesh_world import mesh_world  # open3d (1.4 s to import) only for mesh scenes

    model = mesh_world(source.path)
    problem = _scene_problem(model.scene)
    if problem:
        raise CommCPError(f"{source.path}: {problem}")
    return model


def _check_file(source: FileScene) -> None:
    """A scene file and its questions, read and checked in full (JSON, milliseconds)."""
    scene = read_scene_file(source.path)
    questions = questions_path(source.path)
    if questions.exists():
        read_questions_file(questions, scene)


def _check_mesh(source: MeshScene) -> None:
    """A mesh scene's files exist and its annotations parse (the mesh is read by load_world)."""
    from sim_host.mesh import read_annotations

    _, notes = mesh_paths(source.path)
    read_annotations(notes)
    questions = questions_path(source.path)
    if questions.is_file():
        from sim_host.benchmark.files import load_questions

        load_questions(questions)


def _no_check(_source: SceneConfig) -> None:
    """A source whose inputs :func:`check_inputs` does not check before the run."""


@dataclass(frozen=True)
class Source:
    """A world source: ``build`` (its scene configuration to a :class:`WorldModel`) and
    ``check``, the cheap checks of its inputs a launcher runs before it starts anything."""

    build: Callable[[Any], WorldModel]
    check: Callable[[Any], None] = _no_check


# The world sources by name (``scene.source``, a registered SceneConfig kind); see sim_host.sources.
SOURCES: dict[str, Source] = {
    "procedural": Source(_procedural),
    "file": Source(_file, _check_file),
    "mesh": Source(_mesh, _check_mesh),
}


def register_source(
    name: str,
    build: Callable[[Any], WorldModel],
    config: type[SceneConfig] | None = None,
    check: Callable[[Any], None] = _no_check,
) -> None:
    """Add a world source: ``build`` makes a WorldModel of its scene configuration, an
    instance of ``config`` (a :class:`SceneConfig` subclass holding the source's own keys,
    registered here as ``scene.source = name``; None: a kind already registered under
    ``name``); ``check`` checks its input files before a run starts."""
    if config is not None:
        SceneConfig.variants.register(name)(config)
    SceneConfig.variants.get(name)  # a ConfigError when no configuration kind has the name
    SOURCES[name] = Source(build, check)


def build_world(source: SceneConfig) -> WorldModel:
    found = SOURCES.get(source.source)
    if found is None:
        raise CommCPError(f"scene.source: no world source {source.source!r} (known: {', '.join(sorted(SOURCES))})")
    return found.build(source)


def check_inputs(cfg: RunConfig) -> None:
    """The cheap checks of the run's input files (raises CommCPError "<path>: <problem>"):
    its source's own (a scene file and its questions are read and checked in full; a mesh
    scene's files must exist and its annotations parse, the mesh itself is read only by
    :func:`load_world`)."""
    found = SOURCES.get(cfg.scene.source)
    if found is not None:
        found.check(cfg.scene)


def _question_pool(cfg: RunConfig, scene: Scene) -> list[tuple[GroundedQuestion, str]]:
    from sim_host.benchmark.questions import TooFewQuestions, generate_questions

    if cfg.scene.source_path():  # a scene file's (a mesh benchmark's pointer's) questions lie beside it
        path = questions_path(cfg.scene.source_path())
        if path.is_file():
            return read_questions_file(path, scene)
    # Exactly the questions the team asks (picking is greedy: the first k never depend on the count).
    try:
        return generate_questions(scene, np.random.default_rng([cfg.scene.seed, 7]), _team_questions(cfg))
    except TooFewQuestions as exc:
        raise CommCPError(f"{exc}: {_what_fits(cfg, exc.available)}") from None


def _team_questions(cfg: RunConfig) -> int:
    return cfg.robots.count * cfg.robots.questions_per_robot


def _what_fits(cfg: RunConfig, available: int) -> str:
    """The changes that make a team fit a scene with ``available`` questions."""
    robots, per = cfg.robots.count, cfg.robots.questions_per_robot
    fits = [f"{robots} robots x {per} questions need {robots * per}; what fits:"]
    if available // robots >= 1:
        fits.append(f"--robots.questions_per_robot={available // robots} ({robots} robots),")
    if available // per >= 1:
        fits.append(f"--robots.count={available // per} (x {per} questions),")
    if isinstance(cfg.scene, ProceduralScene):
        fits.append("a larger house (--scene.size=large)")
    elif cfg.scene.source_path():
        fits.append(f"a questions file {questions_path(cfg.scene.source_path())}")
    else:
        fits[-1] = fits[-1].rstrip(",")
    return " ".join(fits)


def assign_owners(
    pool: list[tuple[GroundedQuestion, str]], rids: list[str], per_robot: int
) -> list[tuple[GroundedQuestion, str]]:
    """The first ``per_robot * len(rids)`` questions, dealt round-robin to the robots."""
    need = per_robot * len(rids)
    if len(pool) < need:
        raise CommCPError(
            f"the scene has {len(pool)} questions; {len(rids)} robots x {per_robot} need {need} "
            f"(for a benchmark: commcp dataset generate --questions {need}; or fewer --robots.questions_per_robot)"
        )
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


def read_questions_file(path: str | Path, scene: Scene) -> list[tuple[GroundedQuestion, str]]:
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
