"""What a robot sends to Rerun stays small: RGB as JPEG, depth and instances decimated, and
live a bounded number of camera frames and map updates per wall second."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace
from typing import cast

import numpy as np
import pytest

import agents.viz as agents_viz
from agents.agent import AgentBrain
from agents.viz import DECIMATE, Pacer, log_camera
from commcp_runtime.config import RerunConfig, load_config
from commcp_runtime.grid import GridSpec
from commcp_runtime.schema import Observation
from commcp_runtime.viz import RerunSink, part_path, paths

from .helpers import rows_on
from .test_orientation import read_back


def test_pacer_bounds_the_rate_and_zero_means_every_call() -> None:
    pace = Pacer(4.0)
    assert [pace.due(t) for t in (0.0, 0.1, 0.2, 0.26, 0.3, 0.52)] == [True, False, False, True, False, True]
    assert all(Pacer(0.0).due(t) for t in (0.0, 0.0, 0.001))


def test_live_defaults_are_bounded() -> None:
    cfg = RerunConfig()
    assert 0 < cfg.camera_hz <= cfg.map_hz <= 10


def test_camera_is_sent_as_jpeg_and_decimated_depth(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    h, w = 240, 320
    obs = SimpleNamespace(
        rgb=rng.integers(0, 255, (h, w, 3), dtype=np.uint8),
        depth=rng.random((h, w), dtype=np.float32) * 5,
        instance=rng.integers(0, 40, (h, w), dtype=np.int32),
    )
    target = tmp_path / "run.rrd"
    sink = RerunSink("save", str(target), "run-cam", "r0")
    sink.submit(lambda rec: log_camera(rec, "r0", cast(Observation, obs)), t=0.0, step=0)
    sink.close()
    logged = read_back(part_path(target, "r0"))
    rgb = logged[paths.robot("r0", "camera/rgb")]
    assert rgb["media_type"] == ["image/jpeg"] and len(bytes(rgb["blob"][0])) < h * w * 3 / 4
    for leaf in ("camera/depth", "camera/instance"):
        fmt = logged[paths.robot("r0", leaf)]["format"][0]
        assert (fmt["width"], fmt["height"]) == (w // DECIMATE, h // DECIMATE), leaf


class _Clock:
    def __init__(self) -> None:
        self.now = 0.0

    def monotonic(self) -> float:
        return self.now


def test_live_every_step_carries_the_pose_and_path_and_the_maps_only_when_due(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Two steps a wall second under a 1 Hz map cap: pose and path in all four steps (so the
    robot moves and the viewer's timeline follows every step), grid and frontiers in two."""
    clock = _Clock()
    monkeypatch.setattr(agents_viz, "snapshot", lambda brain, obs, decision, path: _snapshot(obs, path))
    cfg = load_config()
    cfg = replace(
        cfg,
        rerun=replace(cfg.rerun, mode="connect", target="rerun+http://127.0.0.1:1/proxy", map_hz=1.0, camera_hz=0.001),
    )
    target = tmp_path / "run.rrd"
    sink = RerunSink("save", str(target), "run-track", "r0")
    viz = agents_viz.AgentViz(cfg, "r0", sink, clock.monotonic)
    book = SimpleNamespace(accepted=set(), questions={}, own_open=lambda: [])
    brain = cast(AgentBrain, SimpleNamespace(book=book))
    rng = np.random.default_rng(0)
    for i in range(4):
        clock.now = 0.5 * i
        obs = SimpleNamespace(
            pose=(0.1 * i, 0.0, 0.0), sim_time=1.5 * i, step=i, rgb=rng.integers(0, 255, (8, 8, 3), dtype=np.uint8),
            depth=np.ones((8, 8), np.float32), instance=np.zeros((8, 8), np.int32),
        )  # fmt: skip
        viz.step(cast(Observation, obs), brain, None)
    viz.pending = None
    sink.close()
    rows = rows_on(part_path(target, "r0"))
    assert rows["robots/r0/map/pose"] == 4 and rows["robots/r0/map/path"] == 4, rows
    assert rows["robots/r0/map/grid"] == 2 and rows["robots/r0/map/frontiers"] == 2, rows
    assert rows["robots/r0/camera/rgb"] == 1, rows


def _snapshot(obs: Observation, path: list[tuple[float, float]]) -> agents_viz.MapSnapshot:
    spec = GridSpec(-1.0, -2.0, 0.1, 20, 10)
    explored = np.zeros(spec.shape_xy, bool)
    return agents_viz.MapSnapshot(spec, explored, explored, None, [(0.5, 0.5)], [1.0], None, obs.pose, list(path))
