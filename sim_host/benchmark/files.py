"""Benchmark files on disk: scenes, questions, calibration pairs and the summary.

Layout of a benchmark directory ``DIR``::

    DIR/test/scene_000.json             a scene (sim_host.world.io format)
    DIR/test/scene_000.questions.json   its questions with their correct letters
    DIR/calibration/...                 the same for the calibration split
    DIR/calibration/pairs.json          relevance calibration pairs (calibration.py)
    DIR/summary.json, DIR/summary.md    counts per split

Seeds: the split plan comes from ``np.random.default_rng([seed, split])`` (split 0 test,
1 calibration; default ``seed`` :data:`DEFAULT_SEED`), which draws distinct scene seeds and
deals size classes in equal thirds (small, medium, large) in a random order. A scene's
questions come from ``default_rng([scene_seed, QUESTION_STREAM])`` and its calibration
pairs from ``default_rng([scene_seed, PAIR_STREAM])``, so each depends on the scene alone.
A seed whose scene cannot be generated, or about which fewer than 12 questions can be
asked, is reported and replaced by the plan's next seed (with the same size class).
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from commcp_runtime.errors import CommCPError
from commcp_runtime.files import write_atomic
from commcp_runtime.inputs import read_json_file
from commcp_runtime.schema import GroundedQuestion
from sim_host.benchmark.calibration import balance, save_pairs, scene_pairs
from sim_host.benchmark.questions import QUESTIONS_PER_SCENE, Question, generate_questions
from sim_host.world import Scene, generate_scene, save_scene

DEFAULT_SEED = 2024
QUESTION_STREAM, PAIR_STREAM, BALANCE_STREAM = 1, 2, 3
SPLITS = ("test", "calibration")
QUESTIONS_FORMAT = "commcp-questions/1"
SIZE_ORDER = ("small", "medium", "large")
Progress = Callable[[str], None]


def plan_split(count: int, seed: int, split: int) -> tuple[list[str], Iterator[int]]:
    """The size classes of the ``count`` scenes (equal thirds, shuffled) and an endless
    stream of distinct scene seeds (a skipped seed is replaced by the next one)."""
    rng = np.random.default_rng([seed, split])
    classes = [SIZE_ORDER[i % 3] for i in range(count)]
    return [classes[i] for i in rng.permutation(count)], _seeds(rng, split)


def _seeds(rng: np.random.Generator, split: int) -> Iterator[int]:
    seen: set[int] = set()
    while True:
        scene_seed = int(rng.integers(split * 2**30, (split + 1) * 2**30))  # splits disjoint
        if scene_seed not in seen:
            seen.add(scene_seed)
            yield scene_seed


def _scene_and_questions(
    scene_seed: int, size: str, progress: Progress, questions: int = QUESTIONS_PER_SCENE
) -> tuple[Scene, list[Question]] | None:
    """The scene and its questions, or None (reported) if either cannot be made."""
    try:
        scene = generate_scene(scene_seed, size)
    except (ValueError, CommCPError) as exc:  # a generator failure: skip this seed
        progress(f"seed {scene_seed} ({size}): scene generation failed ({exc}); next seed")
        return None
    try:
        rng = np.random.default_rng([scene.seed, QUESTION_STREAM])
        return scene, generate_questions(scene, rng, questions)
    except CommCPError as exc:
        progress(f"seed {scene_seed} ({size}): {exc}; next seed")
        return None


def question_to_dict(spec: GroundedQuestion, letter: str) -> dict[str, Any]:
    return {
        "qid": spec.qid,
        "owner": spec.owner,
        "qtype": spec.qtype,
        "text": spec.text,
        "choices": list(spec.choices),
        "target_categories": list(spec.target_categories),
        "evidence_ids": list(spec.evidence_ids),
        "attribute": spec.attribute,
        "room": spec.room,
        "answer": letter,
    }


def save_questions(path: Path, scene: Scene, questions: list[Question]) -> None:
    data = {
        "format": QUESTIONS_FORMAT,
        "scene_id": scene.scene_id,
        "scene_file": path.name.replace(".questions.json", ".json"),
        "questions": [question_to_dict(s, a) for s, a in questions],
    }
    write_atomic(path, json.dumps(data, indent=1) + "\n")


def _question_from(item: Any, where: str) -> Question:
    if not isinstance(item, dict) or "answer" not in item:
        raise CommCPError(f"{where}: expected an object with an 'answer'")
    fields = {k: v for k, v in item.items() if k != "answer"}
    spec = GroundedQuestion._from_fields(fields, where)  # SchemaError is a CommCPError
    letter = item["answer"]
    if letter not in spec.letters:
        raise CommCPError(f"{where}: answer {letter!r} is not one of {spec.letters}")
    return spec, str(letter)


def load_questions(path: str | Path, scene_id: str | None = None) -> list[Question]:
    """(spec, correct letter) pairs of a questions file, validated; with ``scene_id``, the
    file must say it belongs to that scene. Errors are CommCPError "<path>: <problem>"."""
    data = read_json_file(path, "questions")
    if not isinstance(data, dict) or data.get("format") != QUESTIONS_FORMAT:
        raise CommCPError(f"{path}: not a {QUESTIONS_FORMAT} file")
    if scene_id is not None and data.get("scene_id") != scene_id:
        raise CommCPError(f"{path}: the questions are for scene {data.get('scene_id')!r}, the scene is {scene_id!r}")
    items = data.get("questions")
    if not isinstance(items, list) or not items:
        raise CommCPError(f"{path}: 'questions' must be a non-empty list")
    try:
        out = [_question_from(q, f"questions[{i}]") for i, q in enumerate(items)]
    except CommCPError as exc:
        raise CommCPError(f"{path}: {exc}") from None
    if len({s.qid for s, _ in out}) != len(out):
        raise CommCPError(f"{path}: duplicate qids")
    return out


def write_split(
    out: Path, split: str, count: int, seed: int, progress: Progress, n_questions: int = QUESTIONS_PER_SCENE
) -> None:
    """Generate and save ``count`` scenes with ``n_questions`` questions each (and pairs for
    calibration). The first questions of a scene do not depend on how many are asked for, so
    a benchmark for a larger team extends the default one's scenes and questions."""
    folder = out / split
    folder.mkdir(parents=True, exist_ok=True)
    classes, seeds = plan_split(count, seed, SPLITS.index(split))
    pairs = []
    written = 0
    while written < count:
        scene_seed = next(seeds)
        made = _scene_and_questions(scene_seed, classes[written], progress, n_questions)
        if made is None:
            continue
        scene, questions = made
        name = f"scene_{written:03d}"
        save_scene(scene, folder / f"{name}.json")
        save_questions(folder / f"{name}.questions.json", scene, questions)
        if split == "calibration":
            pairs += scene_pairs(scene, questions, np.random.default_rng([scene_seed, PAIR_STREAM]))
        written += 1
        progress(
            f"[{split} {written}/{count}] {name} {scene.scene_id} "
            f"{scene.area_m2:.1f} m2, {len(scene.rooms)} rooms, {len(questions)} questions"
        )
    if split == "calibration":
        save_pairs(balance(pairs, np.random.default_rng([seed, BALANCE_STREAM])), folder / "pairs.json")
