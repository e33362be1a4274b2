"""A two-robot episode with ``--rerun save``: one merged file with every documented entity."""

from __future__ import annotations

import os
import signal
import subprocess
from pathlib import Path

import pytest

from commcp_runtime.viz import paths
from tests.conftest import Children

from .helpers import rows_on, static_paths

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
    assert {paths.ROOMS, paths.WALLS, paths.OBJECTS} <= static_paths(target)
