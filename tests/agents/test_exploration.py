from __future__ import annotations

import numpy as np

from agents.exploration import Explorer
from commcp_runtime.geometry import Pose2D

from .helpers import episode


def test_no_frontier_means_turning_then_stopping_never_stalling() -> None:
    spec = episode()
    ex = Explorer(spec.bounds, Pose2D(1.0, 1.0, 0.0), spec.camera, np.random.default_rng(0), use_tsdf=False)
    pose = Pose2D(1.0, 1.0, 0.0)
    kinds = []
    for step in range(5):
        d = ex.decide(pose, step, ["q0"], use_values=True)
        kinds.append(d.kind)
        pose = Pose2D(pose.x, pose.y, d.yaw)
        assert d.reason
    assert kinds == ["turn", "turn", "turn", "exhausted", "exhausted"]
