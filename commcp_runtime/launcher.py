"""``commcp up``: start the processes of one run as separate OS processes and supervise them.

Children are started with ``subprocess`` (never ``fork`` after a Zenoh session exists), in
their own process groups so that the launcher decides how they stop: on Ctrl-C, on
SIGTERM or when the primary process (the sim host) ends, every child gets SIGINT, then
SIGTERM, then SIGKILL, each after a grace period. Their output is
streamed line by line with a ``[name]`` prefix. A child that fails does not end the run
(the sim host goes on without a lost robot), but the exit code is then non-zero.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import signal
import socket
import sys
from dataclasses import dataclass, field

GRACE_S = 5.0


@dataclass
class ProcSpec:
    name: str
    argv: list[str]
    primary: bool = False
    env: dict[str, str] = field(default_factory=dict)


@dataclass
class _Running:
    spec: ProcSpec
    proc: asyncio.subprocess.Process
    pump: asyncio.Task[None]
    stopped_by_us: bool = False


def free_port() -> int:
    """A free TCP port on loopback (bound and released; good enough for local runs)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def module_argv(module: str, *args: str) -> list[str]:
    return [sys.executable, "-m", module, *args]


async def _pump(name: str, stream: asyncio.StreamReader | None, width: int) -> None:
    if stream is None:
        return
    prefix = f"[{name}]".ljust(width + 2)
    while line := await stream.readline():
        sys.stdout.write(f"{prefix} {line.decode(errors='replace').rstrip()}\n")
        sys.stdout.flush()


async def _start(spec: ProcSpec, width: int) -> _Running:
    env = {**os.environ, "PYTHONUNBUFFERED": "1", **spec.env}
    proc = await asyncio.create_subprocess_exec(
        *spec.argv, stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.STDOUT,
        env=env, start_new_session=True,
    )
    return _Running(spec, proc, asyncio.create_task(_pump(spec.name, proc.stdout, width)))


async def _stop(running: list[_Running]) -> None:
    alive = [r for r in running if r.proc.returncode is None]
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
        if not alive:
            return
        for r in alive:
            r.stopped_by_us = True
            with contextlib.suppress(ProcessLookupError):
                os.killpg(r.proc.pid, sig)
        waits = [asyncio.create_task(r.proc.wait()) for r in alive]
        await asyncio.wait(waits, timeout=GRACE_S)
        alive = [r for r in alive if r.proc.returncode is None]


def _failed(r: _Running) -> bool:
    code = r.proc.returncode
    killed = code in (-signal.SIGINT, -signal.SIGTERM, -signal.SIGKILL)
    return code not in (0, None) and not (r.stopped_by_us and killed)


async def launch(specs: list[ProcSpec]) -> int:
    """Run ``specs`` until the primary exits, a child fails or the launcher is signalled."""
    width = max(len(s.name) for s in specs)
    running: list[_Running] = []
    loop = asyncio.get_running_loop()
    interrupted = asyncio.Event()
    for signum in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(signum, interrupted.set)
    try:
        for spec in specs:
            running.append(await _start(spec, width))
        await _watch(running, interrupted)
    finally:
        await _stop(running)
        await asyncio.gather(*(r.pump for r in running), return_exceptions=True)
        for signum in (signal.SIGINT, signal.SIGTERM):
            loop.remove_signal_handler(signum)
    return _summary(running, interrupted.is_set())


async def _watch(running: list[_Running], interrupted: asyncio.Event) -> None:
    waits = {asyncio.create_task(r.proc.wait()): r for r in running}
    stop_wait = asyncio.create_task(interrupted.wait())
    pending = set(waits)
    try:
        while pending:
            done, pending = await asyncio.wait(pending | {stop_wait}, return_when=asyncio.FIRST_COMPLETED)
            if stop_wait in done:
                return
            pending.discard(stop_wait)
            for task in done:
                r = waits[task]
                if r.spec.primary:
                    return
                if _failed(r):  # the run goes on: the sim schedules around a lost robot
                    sys.stdout.write(f"[up] {r.spec.name} exited with code {r.proc.returncode}; "
                                     "the run goes on without it\n")
    finally:
        stop_wait.cancel()


def _summary(running: list[_Running], interrupted: bool) -> int:
    failed = [r for r in running if _failed(r)]
    for r in failed:
        sys.stdout.write(f"[up] {r.spec.name} failed with exit code {r.proc.returncode}\n")
    if interrupted:
        sys.stdout.write("[up] interrupted; all processes stopped\n")
    return 1 if failed else (130 if interrupted else 0)
