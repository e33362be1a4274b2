"""The reaper kills a dead worker's descendants, even ones in sessions of their own (as vLLM's
spawned engine processes may be), and never a process that merely reuses a pid."""

from __future__ import annotations

import subprocess
import sys
import time

import pytest

from inference_worker.reaper import Snapshot, descendants, kill_survivors, running

# A stand-in for a worker: optionally its reaper, then a grandchild in a new session (a group
# kill of the worker would not reach it), its pid printed, then it waits to be killed.
WORKER = """
import subprocess, sys, time
from inference_worker.reaper import start_reaper
if sys.argv[1] == "reaper":
    start_reaper(interval=0.1)
child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(120)"], start_new_session=True)
print(child.pid, flush=True)
time.sleep(120)
"""


def gone_within(process: Snapshot, seconds: float) -> bool:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        if not running(process):
            return True
        time.sleep(0.05)
    return not running(process)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="/proc")
@pytest.mark.parametrize("mode", ["reaper", "none"])
def test_a_sigkilled_workers_grandchild_dies_only_with_a_reaper(mode: str) -> None:
    worker = subprocess.Popen([sys.executable, "-c", WORKER, mode], stdout=subprocess.PIPE, text=True)
    grandchild: Snapshot = {}
    try:
        assert worker.stdout is not None
        pid = int(worker.stdout.readline())
        grandchild = {pid: descendants(worker.pid)[pid]}
        time.sleep(1.0)  # the reaper (every 0.1 s) has seen the grandchild
        worker.kill()
        worker.wait(timeout=10)
        if mode == "reaper":
            assert gone_within(grandchild, 5), "the reaper left the dead worker's grandchild running"
        else:  # the test can fail: without a reaper the grandchild lives on
            assert not gone_within(grandchild, 1)
    finally:
        worker.kill()
        kill_survivors(grandchild)


def test_a_reused_pid_is_not_killed() -> None:
    other = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        assert kill_survivors({other.pid: "0"}) == []  # another start time: not the process seen
        assert other.poll() is None
    finally:
        other.kill()
        other.wait(timeout=10)
