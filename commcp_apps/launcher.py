"""Process supervision for ``commcp up`` and the bench: start, watch, restart, stop.

Children are started with ``subprocess`` (never ``fork`` after a Zenoh session exists) or
from the bench's pre-imported fork server, each in its own process group so that the
supervisor decides how they stop: every child gets SIGINT, then SIGTERM, then SIGKILL,
each after a grace period. Their output is streamed line by line with a ``[name]`` prefix.

Each :class:`ProcSpec` carries a :class:`RestartPolicy`, as dora and systemd have:
``never`` (the default), or ``on-failure``: a child that exits with a non-zero code (or is
killed by a signal) that the supervisor did not ask for is started again with the same
argv, after a backoff that doubles from ``backoff_s`` up to ``backoff_max_s``, at most
``max_restarts`` times within any ``window_s`` seconds; exit code 2 (a condition the process explained and a restart
cannot change) is never restarted. Every loss and restart is kept in
:attr:`Supervisor.events`.

Local runs need no TCP port picked in advance and open none (:mod:`commcp_apps.local_endpoints`).
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import signal
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol, TextIO

from commcp_apps.local_endpoints import local_hub as local_hub
from commcp_apps.local_endpoints import local_peer as local_peer
from commcp_apps.local_endpoints import socket_dir as socket_dir
from commcp_apps.local_endpoints import unix_endpoint as unix_endpoint
from commcp_apps.orphans import child_hook
from commcp_runtime.config import ModelConfig, RunConfig, to_overrides
from commcp_runtime.config.sections import RESTART_MODES, RestartMode
from commcp_runtime.config.variants import ModelRole
from commcp_runtime.errors import CommCPError
from commcp_runtime.files import write_log_line

GRACE_S = 5.0
NEVER: RestartMode = "never"
ON_FAILURE: RestartMode = "on-failure"


@dataclass(frozen=True)
class RestartPolicy:
    """``final_codes``: exit codes never restarted. A ``commcp`` process exits 2 after it
    explained a condition a restart cannot change (bad input, its robot retired, the sim
    host gone), as systemd's ``RestartPreventExitStatus``."""

    mode: RestartMode = NEVER
    max_restarts: int = 5  # within any window_s seconds (systemd's StartLimitBurst / IntervalSec)
    window_s: float = 60.0
    backoff_s: float = 0.5
    backoff_max_s: float = 8.0
    final_codes: tuple[int, ...] = (2,)

    def __post_init__(self) -> None:
        if self.mode not in RESTART_MODES:
            raise CommCPError(f"restart policy must be one of {', '.join(RESTART_MODES)}, got {self.mode!r}")
        if self.max_restarts < 0 or self.backoff_s < 0 or self.backoff_max_s < self.backoff_s:
            raise CommCPError("restart policy: max_restarts >= 0 and 0 <= backoff_s <= backoff_max_s")

    def delay(self, recent: int) -> float:
        """Seconds to wait before the next restart, after ``recent`` restarts in the window."""
        return float(min(self.backoff_s * 2**recent, self.backoff_max_s))


@dataclass
class ProcSpec:
    name: str
    argv: list[str]
    primary: bool = False
    env: dict[str, str] = field(default_factory=dict)
    restart: RestartPolicy = field(default_factory=RestartPolicy)


class ChildProcess(Protocol):
    """An exec'd ``asyncio.subprocess.Process`` or a forked one (the bench's fork server)."""

    @property
    def pid(self) -> int: ...

    @property
    def returncode(self) -> int | None: ...

    async def wait(self) -> int: ...


class Spawner(Protocol):
    """Starts some specs another way (the bench's fork server); the rest are exec'd."""

    def accepts(self, spec: ProcSpec) -> bool: ...

    async def spawn(self, spec: ProcSpec) -> ChildProcess: ...


@dataclass(frozen=True)
class Event:
    """A child's exit as the supervisor saw it (``action``: restarted, gave-up, stopped, exited)."""

    wall_s: float
    name: str
    code: int
    action: str


@dataclass
class Child:
    spec: ProcSpec
    proc: ChildProcess
    pump: asyncio.Task[None]
    restarts: int = 0
    stopped_by_us: bool = False
    final: bool = False  # exited and will not be restarted
    restart_times: list[float] = field(default_factory=list)
    started_at: float = field(default_factory=time.monotonic)  # of its current process

    def recent_restarts(self, now: float) -> int:
        window = self.spec.restart.window_s
        return sum(1 for t in self.restart_times if now - t < window)

    @property
    def failed(self) -> bool:
        """Exited non-zero on its own (a child the supervisor stopped never counts as failed)."""
        code = self.proc.returncode
        return self.final and code not in (0, None) and not self.stopped_by_us


def module_argv(module: str, *args: str) -> list[str]:
    return [sys.executable, "-m", module, *args]


@dataclass(frozen=True)
class ServedModel:
    """A model a worker serves: the ``role`` model (``models.<role>``) of run configuration ``config``."""

    config: RunConfig
    role: ModelRole

    @property
    def model(self) -> ModelConfig:
        return self.config.models.role(self.role)


def config_args(cfg: RunConfig) -> list[str]:
    """``cfg`` as the ``--key=value`` flags every process of a run is started with (the
    ``[bus]`` section left out: each process has its own)."""
    return [f"--{o}" for o in to_overrides(cfg) if not o.startswith("bus.")]


def worker_argv(served: ServedModel, replica: str, *bus: str) -> list[str]:
    """``commcp worker`` serving ``served`` as replica ``replica``, with its bus flags: the
    run configuration as every process gets it (:func:`config_args`) and the role it serves."""
    return module_argv(
        "commcp_apps", "worker", "--role", served.role, *config_args(served.config), "--replica", replica, *bus
    )


Sink = Callable[[str, str], None]  # (child name, line)


def stdout_sink(width: int) -> Sink:
    def write(name: str, line: str) -> None:
        sys.stdout.write(f"{f'[{name}]'.ljust(width + 2)} {line}\n")
        sys.stdout.flush()

    return write


def log_sink(log: TextIO) -> Sink:
    """``[name] line`` into ``log``, flushed line by line (the bench's episode and worker logs)."""

    def write(name: str, line: str) -> None:
        write_log_line(log, f"[{name}] {line}\n")  # a full disk: the line is lost, the error kept

    return write


async def _pump(name: str, stream: asyncio.StreamReader | None, sink: Sink) -> None:
    if stream is None:
        return
    while line := await stream.readline():
        sink(name, line.decode(errors="replace").rstrip())


def _signal(pid: int, sig: int) -> None:
    """Signal the child's process group (or the child alone if it has not made its group yet)."""
    try:
        os.killpg(pid, sig)
    except ProcessLookupError:
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, sig)


class Supervisor:
    """Start ``specs``, restart the ones whose policy says so, stop them all.

    ``sink(name, line)`` hears the children's output; ``notify(line)`` the supervisor's own
    lines (losses, restarts, give-ups); ``spawner`` starts the specs it accepts (the bench's
    fork server). :meth:`logging_to` makes one that writes both into a log file.
    """

    def __init__(
        self,
        specs: list[ProcSpec],
        sink: Sink,
        spawner: Spawner | None = None,
        notify: Callable[[str], None] | None = None,
    ) -> None:
        self.specs, self.sink, self.spawner = specs, sink, spawner
        self.notify = notify or (lambda line: None)
        self.children: list[Child] = []
        self.events: list[Event] = []
        self._exits: asyncio.Queue[Child] = asyncio.Queue()
        self._monitors: list[asyncio.Task[None]] = []
        self._stopping = False
        self._t0 = time.monotonic()

    @classmethod
    def logging_to(cls, specs: list[ProcSpec], log: TextIO, spawner: Spawner | None = None) -> Supervisor:
        """Children's lines as ``[name] line`` and the supervisor's as ``[supervisor] line`` into ``log``."""
        sink = log_sink(log)
        return cls(specs, sink, spawner, notify=lambda line: sink("supervisor", line))

    async def _spawn(self, spec: ProcSpec) -> tuple[ChildProcess, asyncio.StreamReader | None]:
        if self.spawner is not None and self.spawner.accepts(spec):
            forked = await self.spawner.spawn(spec)
            return forked, getattr(forked, "stdout", None)
        env = {**os.environ, "PYTHONUNBUFFERED": "1", **spec.env}
        proc = await asyncio.create_subprocess_exec(
            *spec.argv,
            stdout=asyncio.subprocess.PIPE,
            stderr=asyncio.subprocess.STDOUT,
            stdin=asyncio.subprocess.DEVNULL,
            env=env,
            start_new_session=True,
            preexec_fn=child_hook(),  # dies with this supervisor, even on SIGKILL (commcp_apps.orphans)
        )
        return proc, proc.stdout

    async def start(self) -> None:
        for spec in self.specs:
            proc, stdout = await self._spawn(spec)
            child = Child(spec, proc, asyncio.create_task(_pump(spec.name, stdout, self.sink)))
            self.children.append(child)
            self._monitors.append(asyncio.create_task(self._monitor(child)))

    async def _monitor(self, child: Child) -> None:
        """Wait for the child; restart it while its policy allows; report its final exit."""
        while True:
            code = await child.proc.wait()
            if self._stopping or child.stopped_by_us:
                self._event(child, code, "stopped")
                break
            policy = child.spec.restart
            if code == 0 or policy.mode == NEVER or code in policy.final_codes:
                self._event(child, code, "exited")
                break
            recent = child.recent_restarts(time.monotonic())
            if recent >= policy.max_restarts:
                self._event(child, code, "gave-up")
                self.notify(
                    f"{child.spec.name} exited with code {code}; not restarted (already restarted "
                    f"{recent} times in {policy.window_s:.0f} s)"
                )
                break
            delay = policy.delay(recent)
            self.notify(
                f"{child.spec.name} exited with code {code}; restarting in {delay:.1f} s "
                f"(restart {recent + 1} of at most {policy.max_restarts} in {policy.window_s:.0f} s)"
            )
            child.restart_times.append(time.monotonic())
            self._event(child, code, "restarted")
            await asyncio.sleep(delay)
            if self._stopping:
                break
            await asyncio.gather(child.pump, return_exceptions=True)
            proc, stdout = await self._spawn(child.spec)
            child.proc, child.restarts, child.started_at = proc, child.restarts + 1, time.monotonic()
            child.pump = asyncio.create_task(_pump(child.spec.name, stdout, self.sink))
        child.final = True
        self._exits.put_nowait(child)

    def _event(self, child: Child, code: int, action: str) -> None:
        self.events.append(Event(round(time.monotonic() - self._t0, 3), child.spec.name, code, action))

    async def next_exit(self) -> Child:
        """The next child that exited for good (after its restarts, if any)."""
        return await self._exits.get()

    async def watch(self) -> str:
        """Wait until the primary exits or any child fails for good (after the restarts its
        policy allows); the error ("" when none). A bench episode fails as a whole."""
        for _ in self.children:
            child = await self.next_exit()
            if child.failed:
                return f"{child.spec.name} exited with code {child.proc.returncode}"
            if child.spec.primary:
                return ""
        return ""

    def failed_early(self) -> str:
        """A child that already failed for good, as :meth:`watch` words it ("" when none; for
        long-lived groups such as the bench's workers)."""
        failed = self.failed()
        return f"{failed[0].spec.name} exited with code {failed[0].proc.returncode}" if failed else ""

    def restarts(self) -> dict[str, int]:
        return {c.spec.name: c.restarts for c in self.children if c.restarts}

    def failed(self) -> list[Child]:
        return [c for c in self.children if c.failed]

    async def dump_state(self, wait_s: float = 1.0) -> None:
        """Ask every live child to write its tasks' and threads' stacks into its output (SIGUSR1)."""
        alive = [c for c in self.children if c.proc.returncode is None]
        for child in alive:
            _signal(child.proc.pid, signal.SIGUSR1)
        if alive:
            await asyncio.sleep(wait_s)

    @property
    def stopping(self) -> bool:
        return self._stopping

    async def stop(self) -> None:
        """SIGINT, then SIGTERM, then SIGKILL to every live child's process group."""
        self._stopping = True
        alive = [c for c in self.children if c.proc.returncode is None]
        for child in alive:
            child.stopped_by_us = True
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
            if not alive:
                break
            for child in alive:
                _signal(child.proc.pid, sig)
            await asyncio.wait([asyncio.create_task(c.proc.wait()) for c in alive], timeout=GRACE_S)
            alive = [c for c in alive if c.proc.returncode is None]
        for task in self._monitors:
            task.cancel()
        await asyncio.gather(*self._monitors, return_exceptions=True)
        await asyncio.gather(*(c.pump for c in self.children), return_exceptions=True)


async def launch(specs: list[ProcSpec]) -> int:
    """``commcp up``: run ``specs`` until the primary exits or the launcher is signalled.

    A child that fails for good does not end the run (the sim host goes on without a lost
    robot), but the exit code is then non-zero (2 where the sim exits 2: bad input, a full disk).
    """
    width = max(len(s.name) for s in specs)
    sup = Supervisor(specs, stdout_sink(width), notify=lambda line: print(f"[up] {line}", flush=True))
    loop = asyncio.get_running_loop()
    interrupted = asyncio.Event()
    for signum in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(signum, interrupted.set)
    try:
        await sup.start()
        await _until_primary(sup, interrupted)
    finally:
        await sup.stop()
        for signum in (signal.SIGINT, signal.SIGTERM):
            loop.remove_signal_handler(signum)
    return _summary(sup, interrupted.is_set())


async def _until_primary(sup: Supervisor, interrupted: asyncio.Event) -> None:
    stop_wait = asyncio.create_task(interrupted.wait())
    try:
        while True:
            exit_wait = asyncio.create_task(sup.next_exit())
            done, _ = await asyncio.wait({exit_wait, stop_wait}, return_when=asyncio.FIRST_COMPLETED)
            if stop_wait in done:
                exit_wait.cancel()
                return
            child = exit_wait.result()
            if child.spec.primary:
                return
            if child.failed:  # the run goes on: the sim schedules around a lost robot
                print(
                    f"[up] {child.spec.name} exited with code {child.proc.returncode}; the run goes on without it",
                    flush=True,
                )
    finally:
        stop_wait.cancel()


def _summary(sup: Supervisor, interrupted: bool) -> int:
    for name, count in sup.restarts().items():
        print(f"[up] {name} was restarted {count} time{'s' if count != 1 else ''}", flush=True)
    failed = sup.failed()
    for child in failed:
        print(f"[up] {child.spec.name} failed with exit code {child.proc.returncode}", flush=True)
    if interrupted:
        print("[up] interrupted; all processes stopped", flush=True)
    bad_input = any(c.spec.primary and c.proc.returncode == 2 for c in failed)  # said in one line by the sim
    return (2 if bad_input else 1) if failed else (130 if interrupted else 0)
