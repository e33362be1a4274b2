"""Child process groups whose output goes to a log file, stopped by process group."""

from __future__ import annotations

import asyncio
import contextlib
import os
import signal
from dataclasses import dataclass, field
from typing import Protocol, TextIO

from commcp_runtime.evaluation.prefork import Prefork
from commcp_runtime.launcher import ProcSpec

GRACE_S = 5.0
_STOPPED = (-signal.SIGINT, -signal.SIGTERM, -signal.SIGKILL)


class ChildProcess(Protocol):
    """An exec'd ``asyncio.subprocess.Process`` or a :class:`~commcp_runtime.evaluation.prefork.ForkedProcess`."""

    @property
    def pid(self) -> int: ...

    @property
    def returncode(self) -> int | None: ...

    async def wait(self) -> int: ...


@dataclass
class Child:
    spec: ProcSpec
    proc: ChildProcess
    pump: asyncio.Task[None]


async def _pump(name: str, stream: asyncio.StreamReader | None, log: TextIO) -> None:
    if stream is None:
        return
    while line := await stream.readline():
        log.write(f"[{name}] {line.decode(errors='replace').rstrip()}\n")
        log.flush()


@dataclass
class ProcessGroup:
    """Start ``specs`` (each in its own session, forked from ``prefork`` where it can), watch them, stop them all."""

    specs: list[ProcSpec]
    log: TextIO
    prefork: Prefork | None = None
    children: list[Child] = field(default_factory=list)

    async def start(self) -> None:
        for spec in self.specs:
            if self.prefork is not None and self.prefork.accepts(spec):
                forked = await self.prefork.spawn(spec)
                proc: ChildProcess = forked
                stdout: asyncio.StreamReader | None = forked.stdout
            else:
                env = {**os.environ, "PYTHONUNBUFFERED": "1", **spec.env}
                execd = await asyncio.create_subprocess_exec(
                    *spec.argv, stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.STDOUT,
                    stdin=asyncio.subprocess.DEVNULL, env=env, start_new_session=True)
                proc, stdout = execd, execd.stdout
            self.children.append(Child(spec, proc, asyncio.create_task(_pump(spec.name, stdout, self.log))))

    async def watch(self) -> str:
        """Wait until the primary exits or any child fails; the error ("" when none)."""
        waits = {asyncio.create_task(c.proc.wait()): c for c in self.children}
        pending = set(waits)
        try:
            while pending:
                done, pending = await asyncio.wait(pending, return_when=asyncio.FIRST_COMPLETED)
                for task in done:
                    child = waits[task]
                    code = child.proc.returncode
                    if code not in (0, None):
                        return f"{child.spec.name} exited with code {code}"
                    if child.spec.primary:
                        return ""
            return ""
        finally:
            for task in pending:
                task.cancel()

    async def dump_state(self, wait_s: float = 1.0) -> None:
        """Ask every live child to write its tasks' and threads' stacks into the log (SIGUSR1)."""
        alive = [c for c in self.children if c.proc.returncode is None]
        for child in alive:
            _signal(child.proc.pid, signal.SIGUSR1)
        if alive:
            await asyncio.sleep(wait_s)

    async def stop(self) -> None:
        """SIGINT, then SIGTERM, then SIGKILL to every live child's process group."""
        alive = [c for c in self.children if c.proc.returncode is None]
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
            if not alive:
                break
            for child in alive:
                _signal(child.proc.pid, sig)
            await asyncio.wait([asyncio.create_task(c.proc.wait()) for c in alive], timeout=GRACE_S)
            alive = [c for c in alive if c.proc.returncode is None]
        await asyncio.gather(*(c.pump for c in self.children), return_exceptions=True)

    def failed_early(self) -> str:
        """A child that already exited (for long-lived groups such as workers)."""
        for child in self.children:
            if child.proc.returncode is not None and child.proc.returncode not in _STOPPED:
                return f"{child.spec.name} exited with code {child.proc.returncode}"
        return ""


def _signal(pid: int, sig: int) -> None:
    """Signal the child's process group (or the child alone if it has not made its group yet)."""
    try:
        os.killpg(pid, sig)
    except ProcessLookupError:
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, sig)
