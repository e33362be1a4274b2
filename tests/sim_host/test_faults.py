"""Faults with real processes over one Zenoh hub (a unix socket): an agent killed and
restarted rejoins its episode, a dead sim stops every agent, an episode that lost every
robot makes the sim exit 3."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from sim_host.process import EXIT_ALL_LOST
from tests.conftest import ROOT


class Procs:
    """Child processes logging into files; every one is stopped at teardown."""

    def __init__(self, logs: Path) -> None:
        self.logs = logs
        self.procs: dict[str, subprocess.Popen[bytes]] = {}
        self._files: list[object] = []

    def start(self, name: str, *args: str) -> subprocess.Popen[bytes]:
        log = open(self.logs / f"{name}.log", "ab")  # noqa: SIM115 - closed in stop_all
        self._files.append(log)
        proc = subprocess.Popen(
            [sys.executable, "-m", "commcp_apps", *args],
            cwd=ROOT,
            stdout=log,
            stderr=subprocess.STDOUT,
            start_new_session=True,
            env={**os.environ, "PYTHONUNBUFFERED": "1", "RERUN": "off"},
        )
        self.procs[name] = proc
        return proc

    def log(self, name: str) -> str:
        return (self.logs / f"{name}.log").read_text(errors="replace")

    def wait_for_line(self, name: str, text: str, timeout: float) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if text in self.log(name):
                return
            if self.procs[name].poll() is not None:
                break
            time.sleep(0.2)
        raise AssertionError(f"{text!r} not in {name}'s log within {timeout} s:\n{self.log(name)[-3000:]}")

    def kill(self, name: str) -> None:
        proc = self.procs[name]
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)

    def stop_all(self) -> None:
        for proc in self.procs.values():
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGTERM)
        for proc in self.procs.values():
            try:
                proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(timeout=5)
        for f in self._files:
            f.close()  # type: ignore[attr-defined]


@pytest.fixture
def hub() -> Iterator[str]:
    where = tempfile.mkdtemp(prefix="cc")  # short: a unix socket path has a length limit
    try:
        yield f"unixsock-stream/{where}/hub.sock"
    finally:
        shutil.rmtree(where, ignore_errors=True)


@pytest.fixture
def procs(tmp_path: Path) -> Iterator[Procs]:
    p = Procs(tmp_path)
    try:
        yield p
    finally:
        p.stop_all()


def start_episode(procs: Procs, hub: str, run: str, out: Path, *extra: str) -> list[str]:
    common = ["--run", run, "--scene.seed=4", "--time.t_max=150", *extra]
    procs.start("sim", "sim", *common, "--listen", hub, f"--output.results={out}")
    procs.start("worker", "worker", "--connect", hub)
    agent_args = [*common, "--connect", hub]
    for rid in ("r0", "r1"):
        procs.start(rid, "agent", "--robot", rid, *agent_args)
    return agent_args


@pytest.mark.slow
def test_a_killed_agent_restarted_with_the_same_argv_rejoins(procs: Procs, hub: str, tmp_path: Path) -> None:
    out = tmp_path / "result.json"
    agent_args = start_episode(procs, hub, "rejoin", out, "--robots.rejoin_grace_s=60")
    procs.wait_for_line("r1", "r1 step 6 ", timeout=120)
    procs.kill("r1")
    first_life = procs.log("r1")
    time.sleep(1.0)  # the launcher's restart backoff
    procs.start("r1", "agent", "--robot", "r1", *agent_args)
    assert procs.procs["sim"].wait(timeout=180) == 0, procs.log("sim")[-3000:]
    assert procs.procs["r1"].wait(timeout=20) == 0
    second_life = procs.log("r1")[len(first_life) :]
    assert "r1 rejoined run rejoin" in second_life, second_life[-3000:]
    result = json.loads(out.read_text())
    robots = {r["rid"]: r for r in result["robots"]}
    assert robots["r1"]["rejoins"] == 1 and not robots["r1"]["lost"]
    assert [e["kind"] for e in robots["r1"]["events"]] == ["vanished", "rejoined"]
    assert robots["r0"]["rejoins"] == 0 and robots["r0"]["events"] == []
    assert all(q["letter"] for q in result["questions"])  # scored: every question answered (or forced)
    assert "rejoined 1x" in procs.log("sim")


@pytest.mark.slow
def test_every_agent_stops_with_one_line_when_the_sim_dies(procs: Procs, hub: str, tmp_path: Path) -> None:
    start_episode(procs, hub, "simdies", tmp_path / "result.json")
    for rid in ("r0", "r1"):
        procs.wait_for_line(rid, f"{rid} step 3 ", timeout=120)
    procs.kill("sim")
    killed = time.monotonic()
    for rid in ("r0", "r1"):
        assert procs.procs[rid].wait(timeout=15) == 2
        log = procs.log(rid)
        gone = [line for line in log.splitlines() if "the sim host of run simdies is gone" in line]
        assert len(gone) == 1, log[-3000:]
        assert "no reply within" not in log
    assert time.monotonic() - killed < 15


def test_the_sim_exits_3_when_every_robot_was_lost(procs: Procs, hub: str, tmp_path: Path) -> None:
    out = tmp_path / "result.json"
    sim = procs.start(
        "sim",
        "sim",
        "--run",
        "alllost",
        "--robots.count=1",
        "--robots.join_timeout_s=1",
        "--listen",
        hub,
        f"--output.results={out}",
    )
    assert sim.wait(timeout=60) == EXIT_ALL_LOST, procs.log("sim")[-3000:]
    robot = json.loads(out.read_text())["robots"][0]
    assert robot["lost"] and robot["events"][0]["kind"] == "lost"
    assert "did not start within 1 s" in robot["events"][0]["reason"]
    assert "every robot of run alllost was lost" in procs.log("sim")
