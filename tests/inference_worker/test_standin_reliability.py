"""Reliability of the oracle stand-in measured on rendered views of one small scene.

The views come from the sim's own sensors: a few random poses on free cells and a few
aimed at the questions' evidence objects (from 0.8-5 m, so the sighting quality varies),
so that one small scene gives enough queries with the evidence in view.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from commcp_apps.evaluation.plots import reliability_diagram
from commcp_apps.evaluation.reliability import (
    bins_table,
    cluster_bootstrap,
    reliability,
    reliability_bins,
    summary_table,
)
from commcp_apps.evaluation.standin_probe import (
    AnswerProbe,
    RelevanceQuery,
    confusion,
    free_poses,
    mean_true_probability,
    probe_relevance,
    probe_views,
)
from commcp_runtime.config import CameraConfig
from commcp_runtime.geometry import Pose2D
from commcp_runtime.schema import LETTERS, ObjectInfo
from commcp_runtime.schema.messages import QUESTION_TYPES
from inference_worker.backends.oracle import OracleBackend
from inference_worker.backends.standin import expected_calibration_error
from sim_host.benchmark.calibration import scene_pairs
from sim_host.benchmark.questions import Question, generate_questions
from sim_host.navigation import NavGrid
from sim_host.sensors import Sensors, camera_of
from sim_host.world import Scene, generate_scene

SEED = 3
PIXELS = 320 * 240


def aimed_poses(
    nav: NavGrid, scene: Scene, questions: list[Question], rng: np.random.Generator, per_object: int
) -> list[Pose2D]:
    """Poses on free cells 0.8-5 m from each evidence object, looking at it (±0.3 rad)."""
    free = np.argwhere(nav.free)
    poses = []
    for iid in sorted({i for q, _ in questions for i in q.evidence_ids}):
        x, y, _ = scene.object(iid).position
        near = [nav.spec.centre_rc(int(r), int(c)) for r, c in free]
        near = [p for p in near if 0.8 <= math.hypot(p[0] - x, p[1] - y) <= 5.0]
        for k in rng.permutation(len(near))[:per_object]:
            px, py = near[int(k)]
            poses.append(Pose2D(px, py, math.atan2(y - py, x - px) + float(rng.normal(0.0, 0.3))))
    return poses


@pytest.fixture(scope="module")
def world() -> tuple[Scene, list[Question], list[list[ObjectInfo]], NavGrid]:
    scene = generate_scene(SEED, "small")
    questions = generate_questions(scene, np.random.default_rng([SEED, 1]))
    nav = NavGrid.from_scene(scene)
    sensors = Sensors(scene, camera_of(CameraConfig()))
    rng = np.random.default_rng(0)
    poses = free_poses(nav, rng, 10) + aimed_poses(nav, scene, questions, rng, 4)
    assert all(nav.is_free(p.x, p.y) for p in poses)
    return scene, questions, [list(sensors.sense(p).visible) for p in poses], nav


@pytest.fixture(scope="module")
def probe(world: tuple[Scene, list[Question], list[list[ObjectInfo]], NavGrid]) -> AnswerProbe:
    scene, questions, views, _ = world
    return probe_views(OracleBackend(), scene, questions, views, PIXELS)


def test_binning_by_hand() -> None:
    bins = reliability_bins([0.05, 0.35, 0.39, 0.95, 1.0], [False, True, False, True, True], bins=5)
    assert [b.count for b in bins] == [1, 2, 0, 0, 2]
    assert bins[1].confidence == pytest.approx(0.37) and bins[1].accuracy == 0.5
    assert math.isnan(bins[2].accuracy) and bins[4].accuracy == 1.0
    rel = reliability([0.05, 0.35, 0.39, 0.95, 1.0], [False, True, False, True, True], bins=5)
    # |0 - 0.05| + 2 * |0.5 - 0.37| + 2 * |1 - 0.975|, over 5
    assert rel.ece == pytest.approx((0.05 + 0.26 + 0.05) / 5)
    assert rel.accuracy == 0.6 and rel.n == 5


def test_cluster_bootstrap_resamples_groups() -> None:
    one = cluster_bootstrap([True, False, True, True], ["q", "q", "q", "q"])
    assert one.lo == one.hi == 0.75  # one group: every resample is that group
    hits = [True] * 30 + [False] * 30
    split = cluster_bootstrap(hits, ["a"] * 30 + ["b"] * 30)  # two groups: all right or all wrong
    spread = cluster_bootstrap(hits, list(range(60)))  # sixty independent queries
    assert split.lo <= 0.0 + 1e-12 and split.hi >= 1.0 - 1e-12
    assert 0.35 < spread.lo < 0.5 < spread.hi < 0.65


def test_answer_probe_structure(
    world: tuple[Scene, list[Question], list[list[ObjectInfo]], NavGrid], probe: AnswerProbe
) -> None:
    _, questions, views, _ = world
    assert probe.frames == len(views) and probe.asked == len(views) * len(questions)
    uniform = sum(probe.not_in_view.values()) + sum(probe.off_choices.values())
    assert len(probe.queries) + uniform == probe.asked
    assert len(probe.queries) >= 80, "the aimed views should show the evidence often"
    letters = {q.qid: (len(q.choices), a) for q, a in questions}
    for q in probe.queries:
        n, answer = letters[q.qid]
        assert q.qtype in QUESTION_TYPES and q.answer == answer
        assert 1.0 / n < q.confidence <= 1.0  # a kept query claims something
        assert 0.0 < q.quality <= 1.0 and q.top in LETTERS[:n] and q.supported in LETTERS[:n]
        assert 0.0 <= q.relevance <= 1.0 and q.instances
        assert not q.committed(0.1) or (q.confidence > 0.9 and q.relevance > 0.9)
    assert {q.qtype for q in probe.queries} >= {"identification", "state", "existence"}
    accepted = [q.correct for q in probe.queries if q.committed(0.1)]
    assert len(accepted) >= 20 and np.mean(accepted) > 0.8


def test_answer_confidence_predicts_correctness(probe: AnswerProbe) -> None:
    conf = [q.confidence for q in probe.queries]
    hits = [q.correct for q in probe.queries]
    rel = reliability(conf, hits)
    assert 0.0 <= rel.ece <= 1.0 and rel.ece == expected_calibration_error(conf, hits)
    assert sum(b.count for b in rel.bins) == rel.n == len(conf)
    for b in rel.populated():
        assert b.lo <= b.confidence <= b.hi and 0.0 <= b.accuracy <= 1.0
    high = [h for c, h in zip(conf, hits, strict=True) if c >= 0.9]
    low = [h for c, h in zip(conf, hits, strict=True) if c < 0.75]
    assert len(high) >= 30 and len(low) >= 10
    assert np.mean(high) > np.mean(low) + 0.2
    assert 0.6 < rel.accuracy < 1.0  # a noisy observer: neither always right nor guessing


def test_relevance_probe(world: tuple[Scene, list[Question], list[list[ObjectInfo]], NavGrid]) -> None:
    scene, questions, _, _ = world
    pairs = scene_pairs(scene, questions, np.random.default_rng([SEED, 2]))
    queries = probe_relevance(OracleBackend(), pairs)
    assert len(queries) == len(pairs) >= 40
    assert [q.label for q in queries] == [p.option for p in pairs]
    table = confusion(queries)
    for t in LETTERS:
        assert sum(table[t].values()) == sum(q.label == t for q in queries)
    assert sum(table[t][t] for t in LETTERS) == sum(q.correct for q in queries)
    for q in queries:
        assert sum(q.probabilities) == pytest.approx(1.0) and q.confidence == max(q.probabilities)
    rel = reliability([q.confidence for q in queries], [q.correct for q in queries])
    assert 0.0 <= rel.ece <= 1.0 and 0.7 < rel.accuracy < 1.0
    high = [q.correct for q in queries if q.confidence >= 0.9]
    low = [q.correct for q in queries if q.confidence < 0.8]
    assert np.mean(high) > np.mean(low) + 0.2
    for option in ("A", "B"):
        expected = np.mean([q.p(option) for q in queries if q.label == option])
        assert mean_true_probability(queries, option) == pytest.approx(expected) and expected > 0.25  # above uniform
    strong = probe_relevance(OracleBackend("oracle-llm-strong"), pairs)
    weak = probe_relevance(OracleBackend("oracle-llm-weak"), pairs)
    accuracy = [float(np.mean([q.correct for q in qs])) for qs in (weak, queries, strong)]
    assert accuracy == sorted(accuracy) and accuracy[0] < accuracy[2]


def test_tables_and_diagram(probe: AnswerProbe, tmp_path: Path) -> None:
    rel = reliability([q.confidence for q in probe.queries], [q.correct for q in probe.queries])
    llm = reliability([0.3, 0.95], [False, True])
    text = bins_table({"VLM": rel, "LLM": llm})
    assert text.count("\n") + 1 == 2 + sum(1 for a, b in zip(rel.bins, llm.bins, strict=True) if a.count or b.count)
    assert "| VLM | " in summary_table({"VLM": rel})
    png = reliability_diagram({"VLM": rel, "LLM": llm}, "oracle backend (simulated VLM/LLM)", tmp_path / "r.png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_relevance_query_accessors() -> None:
    q = RelevanceQuery("pillow", "bed", "B", (0.1, 0.6, 0.2, 0.1))
    assert q.top == "B" and q.correct and q.p("C") == 0.2 and q.confidence == 0.6
