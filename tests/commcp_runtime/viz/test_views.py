"""The default blueprint and what a robot's map shows: its own detections and messages,
the ground truth hidden one tab away, labels that cannot pile up, a table that fits."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from agents.viz import MapSnapshot, latest_label, spaced_labels
from commcp_runtime.grid import GridSpec
from commcp_runtime.schema import QuestionSpec
from commcp_runtime.viz import RerunSink, part_path, paths
from commcp_runtime.viz import blueprint as viz_blueprint
from sim_host.viz import question_table

from .helpers import has_data, rows_on


def test_each_robot_map_hides_the_ground_truth_and_a_tab_shows_it() -> None:
    own, truth, *_ = viz_blueprint.robot_specs("r1")
    assert own.hidden == (paths.GROUND_TRUTH,) and paths.GROUND_TRUTH in own.entities
    assert truth.hidden == () and paths.GROUND_TRUTH in truth.entities
    assert "robots/r1/map/**" in own.entities and not any("r0" in e for e in own.entities)
    view = viz_blueprint.view(own, None)
    assert set(view.visualizer_overrides) == {paths.GROUND_TRUTH}
    assert viz_blueprint.view(truth, None).visualizer_overrides == {}
    assert not paths.GROUND_TRUTH.startswith(paths.robot("r1"))


def test_only_the_latest_message_mark_is_labelled() -> None:
    assert latest_label([]) == []
    assert latest_label(["r0 -> r1", "r0 <- r1", "r0 -> r1"]) == ["", "", "r0 -> r1"]


def test_detection_labels_keep_their_distance() -> None:
    seen = (("cup", (1.0, 1.0, 0.8)), ("plate", (1.3, 1.0, 0.8)), ("fridge", (3.0, 1.0, 0.9)), ("cup", (1.0, 1.9, 0.8)))
    assert spaced_labels(seen, gap=(1.6, 0.5)) == ["cup", "", "fridge", "cup"]


def test_question_table_is_narrow_and_keeps_the_text() -> None:
    qs = [
        QuestionSpec(
            qid=f"q{i}",
            owner="r0",
            qtype="existence",
            text="Is there a table lamp in the bedroom, next to the bed by the window? " * 2,
            choices=("yes", "no"),
            target_categories=("table lamp",),
            attribute="exists",
            room="bedroom",
        )
        for i in range(3)
    ]
    doc = question_table(qs, {"q1": "B by r1, 18 s"})
    table = [line for line in doc.splitlines() if line.startswith("|")]
    assert len(table) == 5 and max(len(line) for line in table) < 50, table
    assert "| q1 | r0 | existence | B by r1, 18 s |" in table
    assert all(f"* **q{i}** Is there a table lamp" in doc for i in range(3))


def test_detections_are_logged_as_the_robot_knows_them(tmp_path: Path) -> None:
    from rerun.chunk import RrdReader

    spec = GridSpec(0.0, 0.0, 0.1, 20, 10)
    explored = np.zeros(spec.shape_xy, dtype=bool)
    seen = (("bed", (0.2, 0.5, 0.3)), ("table lamp", (2.0, 0.8, 0.6)))
    snap = MapSnapshot(spec, explored, explored, None, [], [], None, (0.5, 0.5, 0.0), [(0.5, 0.5)], seen)
    target = tmp_path / "run.rrd"
    sink = RerunSink("save", str(target), "run-det", "r0")
    sink.submit(lambda rec: snap.log(rec, "r0"), t=1.0, step=0)
    sink.close()
    part = part_path(target, "r0")
    assert rows_on(part).get(paths.robot("r0", "map/detections")) == 1
    chunk = next(c for c in RrdReader(part).stream().to_chunks() if c.entity_path.endswith("map/detections"))
    batch = chunk.to_record_batch()
    text = str([batch.column(i).to_pylist() for i, f in enumerate(batch.schema) if f.name.endswith(":labels")])
    assert "table lamp" in text and "bed" in text, batch.schema.names


def test_every_view_pattern_is_checkable() -> None:
    for spec in viz_blueprint.all_specs(["r0", "r1"]):
        assert spec.entities or spec.kind in ("image", "table"), spec
        assert has_data(spec.origin, {spec.origin}) or spec.origin == "/"
