"""Whole runs as separate OS processes (sim, worker, agents) on loopback."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from agents.methods import METHODS

from .conftest import ROOT, Children, Episodes

SHORT = ["--scene.seed=4", "--time.t_max=120"]


def up(
    tmp_path: Path, *args: str, timeout: float = 240, env: dict[str, str] | None = None
) -> tuple[dict[str, Any], str]:
    out = tmp_path / "result.json"
    proc = subprocess.run(
        [sys.executable, "-m", "commcp_apps", "up", *args, f"--output.results={out}"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=timeout,
        env={**os.environ, "RERUN": "off", **(env or {})},
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return json.loads(out.read_text()), proc.stdout + proc.stderr


def wait_for_line(proc: subprocess.Popen[bytes], text: str, timeout: float) -> None:
    """Read the process' log (stderr) until a line contains ``text``."""
    assert proc.stderr is not None
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        line = proc.stderr.readline().decode(errors="replace")
        if text in line:
            return
        if not line and proc.poll() is not None:
            break
    raise AssertionError(f"{text!r} not seen in the log within {timeout} s")


def without_wall_time(result: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in result.items() if k != "wall_time_s"}


@pytest.mark.slow
@pytest.mark.parametrize("method", sorted(METHODS))
def test_every_method_runs_an_episode(episodes: Episodes, method: str) -> None:
    result, stdout = episodes.up("--robots", "2", "--method", method, *SHORT)
    assert result["method"] == method and len(result["questions"]) == 6
    assert "SR " in stdout and "completion" in stdout
    for q in result["questions"]:
        assert q["letter"], f"{q['qid']} has no answer (forced answers are given at T_max)"
    if not METHODS[method].communicate:
        assert all(r["messages_sent"] == 0 for r in result["robots"])
    for r in result["robots"]:  # why and when it stopped, and how much floor it had seen
        assert r["stop_reason"] in ("answered", "gave_up", "time_out") and 0.0 < r["coverage"] <= 1.0, r
    assert 0.0 < result["team_coverage"] <= 1.0
    for r in result["robots"]:  # the agent and the sim count messages and shared answers alike
        said = re.search(rf"{r['rid']} stopped at .* (\d+) messages? sent, (\d+) answers? shared", stdout)
        assert said and (int(said[1]), int(said[2])) == (r["messages_sent"], r["answers_shared"]), r


@pytest.mark.slow
def test_same_seed_gives_the_same_episode(tmp_path: Path, episodes: Episodes) -> None:
    """A second run of test_every_method_runs_an_episode[commcp]'s episode (seed 0) is the same."""
    first, log1 = episodes.up("--robots", "2", "--method", "commcp", *SHORT)
    second, log2 = up(tmp_path, "--robots", "2", "--method", "commcp", *SHORT)
    warnings = [line for line in (log1 + log2).splitlines() if " W " in line]
    diff = [(a, b) for a, b in zip(first["questions"], second["questions"], strict=True) if a != b]
    assert without_wall_time(first) == without_wall_time(second), (diff, warnings)


SEED_FREE = ("run", "seed", "wall_time_s", "sender", "seq")


@pytest.mark.slow
def test_mmfbe_is_the_same_for_every_seed(tmp_path: Path, episodes: Episodes) -> None:
    """FBE is a fixed rule and start poses belong to the scene: the seed changes nothing (the
    default seed 0, test_every_method_runs_an_episode[mmfbe]'s episode, against seed 2)."""
    first, _ = episodes.up("--robots", "2", "--method", "mmfbe", *SHORT)
    second, _ = up(tmp_path, "--robots", "2", "--method", "mmfbe", "--seed", "2", *SHORT)
    assert {k: v for k, v in first.items() if k not in SEED_FREE} == {
        k: v for k, v in second.items() if k not in SEED_FREE
    }


@pytest.mark.slow
def test_three_robots(tmp_path: Path) -> None:
    result, _ = up(tmp_path, "--robots", "3", "--method", "commcp", *SHORT)
    assert len(result["questions"]) == 9 and len(result["robots"]) == 3


@pytest.mark.slow
def test_run_survives_a_robot_dying(tmp_path: Path, children: Children, endpoint: str) -> None:
    hub = endpoint  # bound by the sim host below
    out = tmp_path / "result.json"
    common = ["--run", "lost", "--time.t_max=300", "--scene.seed=4", "--agent.log_decisions=false"]
    grace = "--robots.rejoin_grace_s=5"  # lost 5 s after it vanished, not the default 30 s
    sim = children.start("-m", "commcp_apps", "sim", *common, grace, "--listen", hub, f"--output.results={out}")
    children.start("-m", "commcp_apps", "worker", "--connect", hub)
    children.start("-m", "commcp_apps", "agent", "--robot", "r0", *common, "--connect", hub)
    victim = children.start(
        "-m", "commcp_apps", "agent", "--robot", "r1", *common, "--connect", hub, "--agent.method=mmfbe"
    )
    wait_for_line(sim, "robot r1 joined", timeout=120)
    time.sleep(1.0)
    os.killpg(victim.pid, signal.SIGKILL)
    assert sim.wait(timeout=120) == 0
    result = json.loads(out.read_text())
    robots = {r["rid"]: r for r in result["robots"]}
    assert robots["r1"]["lost"] and not robots["r0"]["lost"]
    assert "lost robots: r1" in result["note"]
