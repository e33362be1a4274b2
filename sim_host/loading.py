"""Building a run's world from its config: the scene, its questions, the robots' starts."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from commcp_runtime.config import RunConfig
from commcp_runtime.errors import CommCPError
from commcp_runtime.geometry import Pose2D
from commcp_runtime.schema import QuestionSpec
from sim_host.navigation import NavGrid
from sim_host.world import Scene, generate_scene, load_scene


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
    starts = dict(zip(rids, nav.sample_free_poses(rng, len(rids), min_separation_m=2.0), strict=True))
    return World(scene, nav, questions, starts)


def _scene(cfg: RunConfig) -> Scene:
    source = cfg.scene
    if source.source == "procedural":
        return generate_scene(source.seed, size_class=source.size)
    if source.source == "file":
        return load_scene(source.path)
    from sim_host.mesh import load_mesh_scene  # open3d mesh IO only when asked for

    return load_mesh_scene(source.path).scene


def _question_pool(cfg: RunConfig, scene: Scene) -> list[tuple[QuestionSpec, str]]:
    from sim_host.benchmark.files import load_questions
    from sim_host.benchmark.questions import generate_questions

    if cfg.scene.source == "file":
        path = Path(cfg.scene.path).with_suffix(".questions.json")
        if path.exists():
            return load_questions(path)
    return generate_questions(scene, np.random.default_rng([cfg.scene.seed, 7]))


def assign_owners(pool: list[tuple[QuestionSpec, str]], rids: list[str],
                  per_robot: int) -> list[tuple[QuestionSpec, str]]:
    """The first ``per_robot * len(rids)`` questions, dealt round-robin to the robots."""
    need = per_robot * len(rids)
    if len(pool) < need:
        raise CommCPError(f"the scene has {len(pool)} questions; {len(rids)} robots x {per_robot} need {need}")
    out = []
    for i, (q, letter) in enumerate(pool[:need]):
        owner = rids[i % len(rids)]
        out.append((dataclasses.replace(q, qid=f"q{i}", owner=owner), letter))
    return out
