"""``commcp up`` under faults: an inference worker killed mid-episode is restarted by its
restart policy and the episode ends exactly as an undisturbed one; a killed sim host ends
the run within 15 s with a non-zero code."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import threading
import time
from pathlib import Path
from typing import Any

import pytest

from .conftest import ROOT, Children, Episodes
from .test_end_to_end import SHORT, up, without_wall_time

ORACLE_LLM = ["--models.llm.name=oracle", "--models.llm.backend=oracle", "--agent.log_decisions=true"]


def pids_with(*words: str) -> list[int]:
    """Processes whose command line holds every word (Linux /proc)."""
    out = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            argv = (entry / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        text = [a.decode(errors="replace") for a in argv]
        if all(w in text for w in words):
            out.append(int(entry.name))
    return out


class Lines:
    """Collects a child's stdout lines on a thread; waits for a line holding some text."""

    def __init__(self, proc: subprocess.Popen[bytes], stream: str = "stdout") -> None:
        self.lines: list[str] = []
        self._stream = proc.stdout if stream == "stdout" else proc.stderr
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self) -> None:
        assert self._stream is not None
        for raw in self._stream:
            self.lines.append(raw.decode(errors="replace"))

    def wait_for(self, text: str, timeout: float) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if any(text in line for line in self.lines):
                return
            time.sleep(0.1)
        raise AssertionError(f"{text!r} not in the output within {timeout} s:\n{''.join(self.lines[-40:])}")

    def text(self) -> str:
        self._thread.join(10)
        return "".join(self.lines)


def drain(proc: subprocess.Popen[bytes]) -> tuple[Lines, Lines]:
    """Read both pipes of a child (a full pipe would block it)."""
    return Lines(proc, "stdout"), Lines(proc, "stderr")


def start_up(children: Children, run: str, out: Path, *args: str) -> tuple[subprocess.Popen[bytes], Lines]:
    proc = children.start(
        "-m",
        "commcp_apps",
        "up",
        "-v",  # the per-step lines the tests wait for
        "--run",
        run,
        "--robots",
        "2",
        "--method",
        "commcp",
        *SHORT,
        *ORACLE_LLM,
        f"--output.results={out}",
        *args,
        env={"RERUN": "off"},
    )
    return proc, Lines(proc)


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_a_killed_worker_is_restarted_and_the_episode_is_unchanged(
    tmp_path: Path, children: Children, episodes: Episodes
) -> None:
    """The undisturbed twin is test_every_method_runs_an_episode[commcp]'s episode: ORACLE_LLM
    are the defaults, and neither the run's name nor -v changes an episode."""
    calm, _ = episodes.up("--robots", "2", "--method", "commcp", *SHORT)
    out = tmp_path / "killed.json"
    proc, lines = start_up(children, "killed", out)
    lines.wait_for("r0 step 3 ", 180)
    [worker] = pids_with("worker", "--replica", "killed-0")
    os.kill(worker, signal.SIGKILL)
    assert proc.wait(timeout=300) == 0, lines.text()[-4000:]
    text = lines.text()
    assert "worker-oracle exited with code -9; restarting in" in text
    assert "worker-oracle was restarted 1 time" in text
    disturbed: dict[str, Any] = json.loads(out.read_text())
    assert disturbed.pop("run") == "killed" and calm.pop("run") != "killed"
    assert without_wall_time(disturbed) == without_wall_time(calm)


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_a_killed_sim_ends_the_run_within_15_s_with_a_non_zero_code(tmp_path: Path, children: Children) -> None:
    proc, lines = start_up(children, "simdies", tmp_path / "never.json")
    lines.wait_for("r1 step 2 ", 180)
    [sim] = pids_with("sim", "--run=simdies")
    os.kill(sim, signal.SIGKILL)
    start = time.monotonic()
    code = proc.wait(timeout=60)
    assert time.monotonic() - start <= 15
    assert code != 0, lines.text()[-3000:]
    assert "sim failed with exit code -9" in lines.text()
    assert not pids_with("--run=simdies"), "a child of the run outlived it"


NUDGE = """
import numpy as np
import open3d as o3d
import sim_host.render as render

_init = render.TriangleRenderer.__init__


class _Nudged:
    def __init__(self, inner):
        self.inner = inner

    def cast_rays(self, rays, nthreads=0):
        hits = dict(self.inner.cast_rays(rays, nthreads=nthreads))
        t_hit = np.nextafter(hits["t_hit"].numpy(), np.float32(np.inf)).astype(np.float32)
        hits["t_hit"] = o3d.core.Tensor.from_numpy(t_hit)
        return hits


def _nudged_init(self, *args, **kwargs):
    _init(self, *args, **kwargs)
    self._raycaster = _Nudged(self._raycaster)


render.TriangleRenderer.__init__ = _nudged_init
"""


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_scene_003_does_not_depend_on_the_ray_casters_last_bit(tmp_path: Path, benchmark_data: Path) -> None:
    """The two committed scene_003 records that no rerun reproduced came from a machine
    whose ray caster returned hit distances one float32 ULP longer (nudging them so here
    reproduced those records bit for bit). A sim host whose ray caster is made to do the
    same (a sitecustomize in its environment) must now give the same episode."""
    scene = [
        "--scene.source=file",
        f"--scene.path={benchmark_data / 'test' / 'scene_003.json'}",
        "--seed",
        "0",
        "--robots",
        "2",
        "--method",
        "commcp",
    ]  # to T_max (905 s): without the fix r1 takes 288 steps, not 350
    here, _ = up(tmp_path, "--run", "here", *scene, timeout=600)
    site = tmp_path / "site"
    site.mkdir()
    (site / "sitecustomize.py").write_text(NUDGE)
    path = os.pathsep.join(p for p in (str(site), str(ROOT), os.environ.get("PYTHONPATH", "")) if p)
    there, _ = up(tmp_path, "--run", "there", *scene, env={"PYTHONPATH": path}, timeout=600)
    assert here.pop("run") == "here" and there.pop("run") == "there"
    assert without_wall_time(here) == without_wall_time(there)


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_a_router_restart_does_not_end_the_episode(tmp_path: Path, children: Children, endpoint: str) -> None:
    """Every process is a Zenoh client of one router (the multi-host deployment); the
    router is killed mid-episode and started again: clients reconnect within seconds,
    tokens come back within the graces, lost publications are recovered, and the episode
    completes with no robot lost."""
    out = tmp_path / "result.json"
    common = [
        "--run",
        "routed",
        "--scene.seed=4",
        "--time.t_max=120",
        "--models.llm.name=oracle",
        "--models.llm.backend=oracle",
        "--agent.log_decisions=true",
    ]
    client = ["--mode", "client", "--connect", endpoint]
    router = children.start("-m", "commcp_apps", "router", "--listen", endpoint)
    sim = children.start("-m", "commcp_apps", "sim", *common, *client, f"--output.results={out}", env={"RERUN": "off"})
    drain(children.start("-m", "commcp_apps", "worker", *common, "--role", "llm", *client))
    agents = [
        children.start("-m", "commcp_apps", "agent", "--robot", rid, *common, *client, env={"RERUN": "off"})
        for rid in ("r0", "r1")
    ]
    logs = {
        name: drain(proc) for name, proc in (("router", router), ("sim", sim), ("r0", agents[0]), ("r1", agents[1]))
    }
    logs["r0"][1].wait_for("r0 step 3 ", 180)
    os.killpg(router.pid, signal.SIGKILL)
    router.wait(10)
    time.sleep(1.0)
    drain(children.start("-m", "commcp_apps", "router", "--listen", endpoint))
    assert sim.wait(timeout=400) == 0, logs["sim"][1].text()[-3000:]
    for agent in agents:
        assert agent.wait(timeout=30) == 0
    result = json.loads(out.read_text())
    assert not any(r["lost"] for r in result["robots"]), result["robots"]
    assert all(q["letter"] for q in result["questions"])
