"""What a robot sends to Rerun stays small: RGB as JPEG, depth and instances decimated, and
live a bounded number of camera frames and map updates per wall second."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace
from typing import cast

import numpy as np

from agents.viz import DECIMATE, Pacer, log_camera
from commcp_runtime.config import RerunConfig
from commcp_runtime.schema import Observation
from commcp_runtime.viz import RerunSink, part_path, paths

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
