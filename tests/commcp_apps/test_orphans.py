"""No orphans: ``kill -9`` of a supervisor takes every process it started with it
(commcp_apps.orphans)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.conftest import ROOT

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux's")


def _stat(pid: int) -> tuple[str, int] | None:
    """A process's state letter and parent, or None when it is gone."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = text.rpartition(")")[2].split()
    return fields[0], int(fields[1])


def descendants(root: int) -> set[int]:
    parents = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit() and (st := _stat(int(entry.name))) is not None:
            parents[int(entry.name)] = st[1]
    found: set[int] = set()
    frontier = {root}
    while frontier:
        frontier = {pid for pid, ppid in parents.items() if ppid in frontier} - found
        found |= frontier
    return found


def alive(pids: set[int]) -> set[int]:
    return {pid for pid in pids if (st := _stat(pid)) is not None and st[0] != "Z"}


def kill_and_count_survivors(argv: list[str], expect: int, tmp_path: Path, start_s: float = 120.0) -> set[int]:
    """Start ``argv``; once it has ``expect`` descendants, SIGKILL it; those alive 5 s later."""
    log = open(tmp_path / "supervisor.log", "wb")  # noqa: SIM115 - closed below
    proc = subprocess.Popen(argv, cwd=tmp_path, stdout=log, stderr=subprocess.STDOUT, start_new_session=True,
                            env={**os.environ, "PYTHONPATH": str(ROOT)})  # fmt: skip
    kids: set[int] = set()
    try:
        deadline = time.monotonic() + start_s
        while len(kids) < expect and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.2)
            kids = descendants(proc.pid)
        assert len(kids) >= expect, (tmp_path / "supervisor.log").read_text()[-3000:]
        time.sleep(1.0)
        kids = descendants(proc.pid)
        proc.kill()
        proc.wait(10)
        time.sleep(5.0)
        return alive(kids)
    finally:
        for pid in alive(kids):
            os.kill(pid, signal.SIGKILL)
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
        log.close()


@pytest.mark.slow  # a whole commcp up over Zenoh: end to end
def test_kill_9_of_commcp_up_leaves_no_process_of_its_run(tmp_path: Path) -> None:
    argv = [sys.executable, "-m", "commcp_apps", "up", "--robots", "2", "--seed", "3", "--run", "orphans"]
    assert kill_and_count_survivors(argv, 4, tmp_path) == set()  # sim, worker, r0, r1


@pytest.mark.slow
def test_kill_9_of_eval_run_leaves_no_process_of_its_bench(tmp_path: Path, benchmark_data: Path) -> None:
    """The bench's worker, its fork server and the episode processes forked from it all go."""
    data = benchmark_data
    argv = [sys.executable, "-m", "commcp_apps", "eval", "run", str(tmp_path / "results"), "--quick",
            "--scenes", "1", "--methods", "commcp", "--jobs", "1", "--data", str(data), "--timeout", "300"]  # fmt: skip
    assert kill_and_count_survivors(argv, 6, tmp_path, start_s=240.0) == set()  # worker, server, sim, r0, r1
