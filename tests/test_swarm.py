"""Swarms: questions scale with the team, and a 16-robot run completes."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from commcp_runtime.config import load_config
from sim_host.benchmark.files import write_split
from sim_host.benchmark.questions import generate_questions
from sim_host.loading import load_world
from sim_host.world import generate_scene
from tests.test_end_to_end import up


def test_asking_for_more_questions_keeps_the_first_ones() -> None:
    scene = generate_scene(3, size_class="small")
    default = generate_questions(scene, np.random.default_rng([3, 7]))
    more = generate_questions(scene, np.random.default_rng([3, 7]), 60)
    assert len(default) == 12 and len(more) == 60
    assert more[:12] == default  # the default benchmark's questions are a prefix of a larger team's
    assert len({spec.text for spec, _ in more}) == 60


def test_a_team_of_32_gets_three_questions_each() -> None:
    world = load_world(load_config(None, ["robots.count=32", "scene.size=large"]))
    owners = [q.owner for q, _ in world.questions]
    assert len(owners) == 96 and all(owners.count(f"r{i}") == 3 for i in range(32))
    assert len(world.starts) == 32


def test_the_benchmark_generator_writes_as_many_questions_as_asked(tmp_path: Path) -> None:
    write_split(tmp_path, "test", 1, 2024, lambda _line: None, n_questions=48)
    [questions] = sorted((tmp_path / "test").glob("*.questions.json"))
    assert len(json.loads(questions.read_text())["questions"]) == 48


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_sixteen_robots_run_an_episode(tmp_path: Path) -> None:
    args = ["--robots", "16", "--method", "commcp", "--scene.size=large", "--time.t_max=40"]
    result, text = up(tmp_path, *args, timeout=800)
    assert len(result["robots"]) == 16 and len(result["questions"]) == 48
    assert all(q["letter"] for q in result["questions"])  # answered, forced at T_max where need be
    assert not any(r["lost"] for r in result["robots"]), text[-3000:]
