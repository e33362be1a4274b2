"""A watchdog that kills a process's descendants once that process is gone, however it ended.

vLLM's multi-process engine (``single_process = "no"``) spawns an engine-core and a worker
process that nothing ties to the inference worker: a worker killed with SIGKILL runs no
exit hook, and they live on, holding the model's memory. :func:`start_reaper` starts
``python -m inference_worker.reaper PID`` as a child of the worker, in a session of its own.
It reads the worker's descendants from ``/proc`` every ``interval`` seconds (each as pid
and start time, so a reused pid is never hit) and, once its parent has changed (the worker
ended), SIGKILLs the last set it saw that still runs, then exits. A process spawned less
than ``interval`` before the worker died can be missed; vLLM spawns its engine at start-up.
Linux only (``/proc``); elsewhere no reaper is started.
"""

from __future__ import annotations

import os
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

from commcp_runtime.errors import CommCPError

PROC = Path("/proc")
Snapshot = dict[int, str]  # pid -> start time (field 22 of /proc/PID/stat)


def _stat(pid: int) -> tuple[int, str, str] | None:
    """(parent pid, start time, state letter) of ``pid``, or None when it is gone."""
    try:
        text = (PROC / str(pid) / "stat").read_text()
    except OSError:
        return None
    fields = text[text.rindex(")") + 2 :].split()  # after "pid (comm) "; comm may hold spaces
    return int(fields[1]), fields[19], fields[0]


def descendants(root: int) -> Snapshot:
    """Every process below ``root`` in the process tree, with its start time."""
    children: dict[int, list[int]] = {}
    starts: Snapshot = {}
    for entry in PROC.iterdir():
        if entry.name.isdigit() and (stat := _stat(int(entry.name))) is not None:
            children.setdefault(stat[0], []).append(int(entry.name))
            starts[int(entry.name)] = stat[1]
    found: Snapshot = {}
    todo = list(children.get(root, []))
    while todo:
        pid = todo.pop()
        if pid in starts and pid not in found:
            found[pid] = starts[pid]
            todo.extend(children.get(pid, []))
    return found


def running(snapshot: Snapshot) -> list[int]:
    """The processes of ``snapshot`` that still run (same pid, same start time), zombies aside."""
    found = []
    for pid, start in snapshot.items():
        stat = _stat(pid)
        if stat is not None and stat[1] == start and stat[2] != "Z":
            found.append(pid)
    return found


def kill_survivors(snapshot: Snapshot) -> list[int]:
    """SIGKILL each process of ``snapshot`` that still runs (same pid, same start time)."""
    killed = []
    for pid in running(snapshot):
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            continue
        killed.append(pid)
    return killed


def watch(parent: int, interval: float) -> list[int]:
    """Until ``parent`` is no longer this process's parent, snapshot its descendants; then kill them.
    After the first snapshot, one byte on stdout tells :func:`start_reaper` that the watch is on."""
    me = os.getpid()
    snapshot: Snapshot = {}
    ready = False
    while os.getppid() == parent:
        snapshot = {pid: start for pid, start in descendants(parent).items() if pid != me}
        if not ready:
            os.write(1, b"r")
            os.dup2(2, 1)  # what the reaper prints from now on goes to the worker's log
            ready = True
        time.sleep(interval)
    return kill_survivors(snapshot)


def start_reaper(interval: float = 0.5, timeout: float = 60.0) -> subprocess.Popen[bytes] | None:
    """The reaper of this process's descendants, once it watches them (None off Linux)."""
    if not PROC.is_dir():
        return None
    argv = [sys.executable, "-m", "inference_worker.reaper", str(os.getpid()), str(interval)]
    proc = subprocess.Popen(argv, start_new_session=True, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE)
    assert proc.stdout is not None
    ready, _, _ = select.select([proc.stdout], [], [], timeout)
    if not ready or proc.stdout.read(1) != b"r":
        stop_reaper(proc)
        raise CommCPError(f"the engine's reaper did not start within {timeout:.0f} s")
    proc.stdout.close()
    return proc


def stop_reaper(proc: subprocess.Popen[bytes] | None) -> None:
    """End a reaper this process no longer needs (its descendants are shut down)."""
    if proc is not None and proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            proc.kill()


def main(argv: list[str]) -> int:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # a Ctrl-C to the terminal is for the worker
    parent, interval = int(argv[0]), float(argv[1]) if len(argv) > 1 else 0.5
    if os.getppid() != parent:
        return 1
    killed = watch(parent, interval)
    if killed:
        print(f"[reaper] worker {parent} ended: killed its {len(killed)} orphaned processes {killed}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
