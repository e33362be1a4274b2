"""Episode processes forked from a server that has already imported the runtime.

A bench episode starts a sim host and one agent per robot. Started as fresh interpreters,
each spends about 1.8 s of CPU importing numpy, scipy, open3d and zenoh before it does
anything, which is about half of a short episode's CPU time on 2 cores. The bench therefore
starts these processes from a :mod:`multiprocessing` fork server that imported
:data:`PRELOAD` once (under the small-process environment). Every child is still its own OS
process in its own session: it opens its own Zenoh session after the fork, writes its
output to a pipe that the bench prefixes into the episode log, and is stopped through its
process group exactly like an exec'd child. Nothing about an episode's result depends on
how its processes were started (``tests/commcp_apps/evaluation/test_prefork.py`` checks that).

Only ``python -m commcp_apps ...`` children whose environment the server already has
are forked; anything else (inference workers, which want their own thread settings) is
exec'd as before.
"""

from __future__ import annotations

import asyncio
import multiprocessing
import multiprocessing.forkserver
import os
import resource
import signal
import sys
from collections.abc import Iterator
from contextlib import contextmanager, suppress
from dataclasses import dataclass, field
from multiprocessing.connection import Connection
from multiprocessing.context import ForkServerContext
from typing import Any

from commcp_apps.launcher import ProcSpec, module_argv
from commcp_apps.orphans import die_with_parent

PRELOAD = ["commcp_apps.cli", "commcp_runtime.bus", "agents.process", "sim_host.process"]
_MODULE_ARGV = module_argv("commcp_apps")


def _child_main(args: list[str], env: dict[str, str], out: Connection) -> None:
    """Runs in the forked child: the CLI; a SIGINT before the CLI could catch it ends the
    child by the signal, as it would end an exec'd process (not with multiprocessing's 1)."""
    try:
        _child_body(args, env, out)
    except KeyboardInterrupt:
        signal.signal(signal.SIGINT, signal.SIG_DFL)
        os.kill(os.getpid(), signal.SIGINT)
        raise


def _child_body(args: list[str], env: dict[str, str], out: Connection) -> None:
    """Own session, dying with the fork server (commcp_apps.orphans), output into the pipe, then the CLI."""
    os.setsid()
    _release_fork_server()
    die_with_parent(os.getppid())
    fd = out.fileno()
    os.dup2(fd, 1)
    os.dup2(fd, 2)
    out.close()
    for stream in (sys.stdout, sys.stderr):
        if hasattr(stream, "reconfigure"):
            stream.reconfigure(line_buffering=True)
    os.environ.update(env)
    sys.argv = ["commcp", *args]
    from commcp_apps.cli import main

    code = main(args)
    usage = resource.getrusage(resource.RUSAGE_SELF)
    print(f"process cpu: user {usage.ru_utime:.2f} s, system {usage.ru_stime:.2f} s, exit code {code}", flush=True)
    sys.exit(code)


def _release_fork_server() -> None:
    """Close this child's copy of the fork server's ``alive`` pipe (multiprocessing hands
    every child one): the server then exits when the bench does, even on SIGKILL, and every
    forked child with it, by :func:`~commcp_apps.orphans.die_with_parent`."""
    server = getattr(multiprocessing.forkserver, "_forkserver", None)
    fd = getattr(server, "_forkserver_alive_fd", None)
    if isinstance(fd, int):
        with suppress(OSError):
            os.close(fd)
        server._forkserver_alive_fd = None  # type: ignore[union-attr]


@contextmanager
def _environment(env: dict[str, str]) -> Iterator[None]:
    saved = {key: os.environ.get(key) for key in env}
    os.environ.update(env)
    try:
        yield
    finally:
        for key, value in saved.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value


@dataclass
class ForkedProcess:
    """The part of ``asyncio.subprocess.Process`` a :class:`~commcp_apps.launcher.Supervisor` uses."""

    process: Any  # multiprocessing.context.ForkServerProcess
    stdout: asyncio.StreamReader
    _exited: asyncio.Event = field(default_factory=asyncio.Event)

    @property
    def pid(self) -> int:
        pid: int = self.process.pid
        return pid

    @property
    def returncode(self) -> int | None:
        code: int | None = self.process.exitcode
        return code

    def watch_exit(self, loop: asyncio.AbstractEventLoop) -> None:
        sentinel = self.process.sentinel

        def ended() -> None:
            loop.remove_reader(sentinel)
            self.process.join(0)  # reads the exit status the fork server wrote
            self._exited.set()

        loop.add_reader(sentinel, ended)

    async def wait(self) -> int:
        await self._exited.wait()
        code: int = self.process.exitcode if self.process.exitcode is not None else 255
        return code


@dataclass
class Prefork:
    """The fork server with ``env`` and :data:`PRELOAD`: :meth:`start` it before any child
    process is started (it swaps ``os.environ`` while it starts); :meth:`spawn` starts it too."""

    env: dict[str, str]
    code: dict[str, str] = field(default_factory=dict)  # the code version it preloaded (set by start)
    _ctx: ForkServerContext = field(default_factory=lambda: multiprocessing.get_context("forkserver"))
    _started: bool = False

    def accepts(self, spec: ProcSpec) -> bool:
        same_env = all(self.env.get(key) == value for key, value in spec.env.items())
        return spec.argv[: len(_MODULE_ARGV)] == _MODULE_ARGV and same_env

    def start(self) -> None:
        if self._started:
            return
        from commcp_apps.evaluation.records import code_version

        self.code = code_version()  # forked children run this code, whatever the tree holds later
        self._ctx.set_forkserver_preload(PRELOAD)
        with _environment(self.env):
            multiprocessing.forkserver.ensure_running()
        self._started = True

    async def spawn(self, spec: ProcSpec) -> ForkedProcess:
        """Fork ``spec`` (which :meth:`accepts`); its stdout and stderr come back as one stream."""
        if not self.accepts(spec):
            raise ValueError(f"{spec.name} cannot be forked from the bench's server")
        loop = asyncio.get_running_loop()
        self.start()  # on the loop's thread: the environment swap never races another start
        reader, writer = self._ctx.Pipe(duplex=False)
        # daemon: should the bench itself die, multiprocessing's exit handler terminates these too.
        proc = self._ctx.Process(
            target=_child_main, args=(spec.argv[len(_MODULE_ARGV) :], spec.env, writer), name=spec.name, daemon=True
        )
        try:
            await asyncio.to_thread(proc.start)
        finally:
            writer.close()
        try:
            stream = asyncio.StreamReader()
            pipe = os.fdopen(os.dup(reader.fileno()), "rb", buffering=0)
            await loop.connect_read_pipe(lambda: asyncio.StreamReaderProtocol(stream), pipe)
        except BaseException:
            proc.kill()
            raise
        finally:
            reader.close()
        child = ForkedProcess(proc, stream)
        child.watch_exit(loop)
        return child
