"""Processes of a hostile-peer episode: starting children, finding the run's sim and r0,
draining their output, sampling their RSS and CPU (``bench/bench_hostile.py``)."""

from __future__ import annotations

import os
import subprocess
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Protocol

ROOT = Path(__file__).resolve().parent.parent
TICK_S = 0.1
CLOCK_TICKS = os.sysconf("SC_CLK_TCK")


class Starter(Protocol):
    """Starts ``python ARGS...`` with piped output (``tests.conftest.Children.start``)."""

    def start(self, *args: str, env: dict[str, str] | None = None) -> subprocess.Popen[bytes]: ...


class Drain:
    """A child's output lines, read on a thread (a full pipe would block the child)."""

    def __init__(self, stream: IO[bytes] | None) -> None:
        self.lines: list[str] = []
        self._thread = threading.Thread(target=self._read, args=(stream,), daemon=True)
        self._thread.start()

    def _read(self, stream: IO[bytes] | None) -> None:
        if stream is not None:
            for raw in stream:
                self.lines.append(raw.decode(errors="replace").rstrip("\n"))

    def text(self, join_s: float = 10.0) -> str:
        self._thread.join(join_s)
        return "\n".join(self.lines)


# --- /proc --------------------------------------------------------------------------------


def argv_of(pid: int) -> list[str]:
    try:
        return [a.decode(errors="replace") for a in Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0") if a]
    except OSError:
        return []


def children_of(pid: int) -> list[int]:
    out = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            if int(stat.rpartition(")")[2].split()[1]) == pid:
                out.append(int(entry.name))
    return out


def command_of(argv: list[str]) -> tuple[str, str]:
    """(``sim`` / ``agent`` / ..., the robot) of a ``python -m commcp_apps CMD ...`` command line."""
    if len(argv) < 4 or argv[1:3] != ["-m", "commcp_apps"]:
        return "", ""
    robot = argv[argv.index("--robot") + 1] if "--robot" in argv[:-1] else ""
    return argv[3], robot


def flag(argv: list[str], name: str) -> str:
    return argv[argv.index(name) + 1] if name in argv[:-1] else ""


@dataclass
class Usage:
    """A process' peak resident memory and CPU seconds, as last sampled."""

    peak_kb: int = 0
    cpu_s: float = 0.0


def sample(pid: int, usage: Usage) -> bool:
    """Update ``usage`` from /proc; False once the process is gone."""
    try:
        status = Path(f"/proc/{pid}/status").read_text()
        stat = Path(f"/proc/{pid}/stat").read_text().rpartition(")")[2].split()
    except OSError:
        return False
    for line in status.splitlines():
        if line.startswith("VmHWM:"):
            usage.peak_kb = max(usage.peak_kb, int(line.split()[1]))
    usage.cpu_s = (int(stat[11]) + int(stat[12])) / CLOCK_TICKS  # utime, stime (fields 14, 15)
    return True


class Sampler:
    """Samples processes every ``TICK_S`` on a thread until they are gone."""

    def __init__(self, pids: dict[str, int]) -> None:
        self.usage = {name: Usage() for name in pids}
        self._pids = pids
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        alive = dict(self._pids)
        while alive and not self._stop.is_set():
            for name, pid in list(alive.items()):
                if not sample(pid, self.usage[name]):
                    del alive[name]
            time.sleep(TICK_S)

    def stop(self) -> dict[str, Usage]:
        self._stop.set()
        self._thread.join(5)
        return self.usage
