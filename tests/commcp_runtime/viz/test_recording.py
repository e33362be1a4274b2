"""A two-robot episode with ``--rerun save``: one merged file with every documented entity."""

from __future__ import annotations

import os
import signal
import subprocess
from pathlib import Path

import pytest

from commcp_runtime.viz import blueprint as viz_blueprint
from commcp_runtime.viz import paths
from tests.conftest import Children

from .helpers import drawn, has_data, rows_on, static_paths

ROBOTS = ("r0", "r1")


def run_up(children: Children, *args: str, timeout: float = 240) -> str:
    env = {k: v for k, v in os.environ.items() if k != "RERUN"}
    proc = children.start("-m", "commcp_apps", "up", *args, env=env)
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGTERM)
        raise
    text = out.decode(errors="replace")
    assert proc.returncode == 0, text[-3000:] + err.decode(errors="replace")[-2000:]
    return text


@pytest.mark.slow
def test_save_merges_one_recording_with_every_entity(tmp_path: Path, children: Children) -> None:
    target = tmp_path / "run.rrd"
    stdout = run_up(children, "--robots", "2", "--method", "mmeuc", "--time.t_max=40", "--rerun", "save", str(target))
    assert target.exists() and not Path(f"{target}.parts").exists(), stdout[-2000:]
    from rerun.chunk import RrdReader

    reader = RrdReader(target)
    assert [(r.application_id, r.recording_id) for r in reader.recordings()] == [("commcp", "run0")]
    assert reader.blueprints(), "the sim's default blueprint is in the merged file"
    rows = rows_on(target)
    for rid in ROBOTS:
        for path in paths.robot_paths(rid, events=False):
            assert rows.get(path, 0) > 0, f"{path} has no data on the sim timeline: {sorted(rows)}"
        assert rows_on(target, "step").get(paths.robot(rid, "map/grid"), 0) > 0
    assert rows.get(paths.QUESTION_TABLE, 0) > 0 and rows.get(paths.question("q0"), 0) > 0
    assert {paths.ROOMS, paths.WALLS, paths.GROUND_TRUTH} <= static_paths(target)
    every_view_has_data(target)


def every_view_has_data(target: Path) -> None:
    """Each view of the default blueprint: every entity it shows got at least one row
    (static or on ``sim``), except message marks and comm lines, which only a method that
    communicates logs (at least one entity of a log view must still have data)."""
    got = set(rows_on(target)) | static_paths(target)
    for spec in viz_blueprint.all_specs(list(ROBOTS)):
        shown = drawn(spec.entities, spec.hidden) or [spec.origin]
        missing = [e for e in shown if not has_data(e, got)]
        if spec.kind == "log":
            assert len(missing) < len(shown), (spec.name, missing)
        else:
            assert not missing, (spec.name, missing, sorted(got))
