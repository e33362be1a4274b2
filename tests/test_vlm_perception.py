"""``--agent.perception=vlm``: a whole episode against the tiny random VLM (tests/tiny_vlm.py).

The model is random, so its answers are poor; what is tested is the path: the agents ask
the VLM worker PERCEIVE with their RGB frame every step, every prompt goes to a real
image-text model through a worker process, and the episode is scored."""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import pytest

from .conftest import ROOT
from .test_end_to_end import up


@pytest.mark.slow
@pytest.mark.timeout(600)
@pytest.mark.skipif(importlib.util.find_spec("torch") is None, reason="needs the worker extras")
def test_an_episode_with_vlm_perception_against_the_tiny_vlm(tmp_path: Path, tiny_vlm: Path) -> None:
    result, stdout = up(
        tmp_path,
        "-v", "--robots", "2", "--method", "commcp", "--scene.seed=4", "--time.t_max=60",
        "--camera.width=160", "--camera.height=120",
        "--agent.perception=vlm",
        "--models.vlm.name=tiny-vlm", "--models.vlm.backend=transformers", f"--models.vlm.path={tiny_vlm}",
        "--models.vlm.send_image=true", "--models.vlm.device=cpu",
        timeout=540,
        env={"OMP_NUM_THREADS": "1"},  # the worker's torch on 2 shared cores
    )  # fmt: skip
    assert len(result["questions"]) == 6 and all(q["letter"] for q in result["questions"])
    assert "SR " in stdout
    perceived = [line for line in stdout.splitlines() if " perceives " in line]
    assert {line.split("]")[0] for line in perceived} == {"[r0", "[r1"}, stdout[-3000:]
    print("\n".join(perceived[:6]))


def test_vlm_perception_with_the_oracle_vlm_is_refused_in_one_line() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "commcp_apps", "up", "--agent.perception=vlm"],
        cwd=ROOT, capture_output=True, text=True, timeout=120, env={**os.environ, "RERUN": "off"},
    )  # fmt: skip
    assert proc.returncode == 2, proc.stdout + proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "agent.perception: vlm needs a real VLM" in lines[0], proc.stderr
