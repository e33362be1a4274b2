"""A logging sink that never blocks the caller: a bounded queue and one daemon thread.

Producers (an agent's or the sim's event loop) submit *jobs*: small closures over copied
data that build rerun archetypes and log them. The worker thread imports rerun, opens the
recording (``save`` to a part file, or ``connect`` to a gRPC server: a closed port costs
the thread, never the loop, its ~5 s timeout) and runs the jobs in order on the ``sim``
duration timeline and the ``step`` sequence timeline. When the queue is full the oldest job
is dropped and counted. A viewer that cannot be reached is a warning, not a failure.
"""

from __future__ import annotations

import atexit
import collections
import logging
import os
import signal
import socket
import threading
import time
import urllib.parse
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal, Protocol

from commcp_runtime.config import RerunConfig

if TYPE_CHECKING:
    from rerun import RecordingStream

log = logging.getLogger("viz")

APPLICATION_ID = "commcp"
DEFAULT_URL = "rerun+http://127.0.0.1:9876/proxy"
QUEUE_SIZE = 256
CLOSE_TIMEOUT_S = 15.0
CONNECT_WAIT_S = 10.0

Job = Callable[["RecordingStream"], None]
BlueprintFactory = Callable[[], Any]


class Sink(Protocol):
    """What loggers talk to; :class:`NullSink` when off, :class:`RerunSink` otherwise."""

    enabled: bool

    def submit(self, job: Job, t: float | None = None, step: int | None = None) -> None: ...

    def close(self) -> None: ...


class NullSink:
    """``rerun.mode = off``: every call is a no-op and rerun is never imported."""

    enabled = False

    def submit(self, job: Job, t: float | None = None, step: int | None = None) -> None:
        return None

    def close(self) -> None:
        return None


@dataclass(frozen=True)
class _Item:
    job: Job
    t: float | None
    step: int | None


def part_path(target: str | Path, process: str) -> Path:
    """Where process ``process`` saves its part of recording file ``target``."""
    return Path(f"{target}.parts") / f"{process}.rrd"


# Where a live sink sends: an .rrd file (save) or a viewer (connect; serve starts one and connects).
SinkMode = Literal["save", "connect"]


class RerunSink:
    """Runs jobs on a daemon thread against one ``RecordingStream`` of the run."""

    enabled = True

    def __init__(
        self,
        mode: SinkMode,
        target: str,
        run: str,
        process: str,
        blueprint: BlueprintFactory | None = None,
        queue_size: int = QUEUE_SIZE,
    ) -> None:
        self.mode, self.target, self.run, self.process = mode, target, run, process
        self.blueprint = blueprint
        self.dropped = 0
        self.logged = 0
        self._queue: collections.deque[_Item] = collections.deque(maxlen=queue_size)
        self._cond = threading.Condition()
        self._closed = False
        self._thread = threading.Thread(target=self._work, name=f"rerun-{process}", daemon=True)
        self._thread.start()
        atexit.register(self.close, at_exit=True)

    # --- producer side (the event loop) -----------------------------------------------------

    def submit(self, job: Job, t: float | None = None, step: int | None = None) -> None:
        with self._cond:
            if self._closed:
                return
            if len(self._queue) == self._queue.maxlen:
                self.dropped += 1
            self._queue.append(_Item(job, t, step))
            self._cond.notify()

    def close(self, at_exit: bool = False) -> None:
        """Drain the queue (bounded by :data:`CLOSE_TIMEOUT_S`), flush, finish the file.

        At interpreter exit a launcher's SIGINT / SIGTERM is ignored meanwhile, so the part
        file is not cut short (the launcher's SIGKILL still bounds it)."""
        with self._cond:
            if self._closed:
                return
            self._closed = True
            self._cond.notify()
        if at_exit:
            _ignore_stop_signals()
        self._thread.join(CLOSE_TIMEOUT_S)
        if self._thread.is_alive():
            log.warning("rerun: %s did not finish logging within %.0f s", self.process, CLOSE_TIMEOUT_S)
        if self.dropped:
            log.warning(
                "rerun: %s dropped %d of %d log jobs (queue full)",
                self.process,
                self.dropped,
                self.dropped + self.logged,
            )

    # --- worker thread ----------------------------------------------------------------------

    def _next(self) -> _Item | None:
        """The oldest job; None once the sink is closed and drained."""
        with self._cond:
            while not self._queue and not self._closed:
                self._cond.wait()
            return self._queue.popleft() if self._queue else None

    def _work(self) -> None:
        rec = self._open()
        failed = 0
        while (item := self._next()) is not None:
            if rec is None:
                continue
            try:
                _run_item(rec, item)
                self.logged += 1
            except Exception as exc:  # a bad job must not end the run's logging
                failed += 1
                if failed <= 3:
                    log.warning("rerun: a log job of %s failed: %s: %s", self.process, type(exc).__name__, exc)
        if rec is not None:
            self._finish(rec)

    def _open(self) -> RecordingStream | None:
        try:
            import rerun as rr

            rec = rr.RecordingStream(APPLICATION_ID, recording_id=self.run, send_properties=self.process == "sim")
            blueprint = self.blueprint() if self.blueprint is not None else None
            if self.mode == "save":
                path = part_path(self.target, self.process)
                path.parent.mkdir(parents=True, exist_ok=True)
                rec.save(path, default_blueprint=blueprint)
            else:
                url = self.target or DEFAULT_URL
                if not reachable(url, CONNECT_WAIT_S):
                    log.warning(
                        "rerun: no viewer at %s after %.0f s; %s logs nothing", url, CONNECT_WAIT_S, self.process
                    )
                    return None
                rec.connect_grpc(url, default_blueprint=blueprint)
                if blueprint is not None:  # active, over the viewer's own (which has no floor bounds)
                    rec.send_blueprint(blueprint, make_active=True, make_default=True)
            return rec
        except Exception as exc:
            log.warning(
                "rerun: %s logs nothing (%s %s: %s: %s)", self.process, self.mode, self.target, type(exc).__name__, exc
            )
            return None

    def _finish(self, rec: RecordingStream) -> None:
        start = time.perf_counter()
        try:
            rec.flush(timeout_sec=CLOSE_TIMEOUT_S / 2)
            rec.disconnect()
        except Exception as exc:
            log.warning("rerun: %s could not flush its recording: %s", self.process, exc)
        log.debug("rerun: %s flushed in %.2f s", self.process, time.perf_counter() - start)


def reachable(url: str, wait_s: float) -> bool:
    """Whether the gRPC server's TCP port accepts a connection within ``wait_s`` (the
    launcher's server may start a moment after its clients)."""
    parsed = urllib.parse.urlsplit(url.removeprefix("rerun+"))
    host, port = parsed.hostname or "127.0.0.1", parsed.port or 9876
    deadline = time.monotonic() + wait_s
    while True:
        try:
            with socket.create_connection((host, port), timeout=1.0):
                return True
        except OSError:
            if time.monotonic() >= deadline:
                return False
            time.sleep(0.25)


def _run_item(rec: RecordingStream, item: _Item) -> None:
    rec.reset_time()
    if item.t is not None:
        rec.set_time("sim", duration=item.t)
    if item.step is not None:
        rec.set_time("step", sequence=item.step)
    item.job(rec)


def _ignore_stop_signals() -> None:
    """While a closing process drains its log, a launcher's SIGINT must not cut the file short."""
    if threading.current_thread() is not threading.main_thread():
        return
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, signal.SIG_IGN)


def disabled_by_env() -> bool:
    return os.environ.get("RERUN", "").strip().lower() in ("off", "0", "false", "no")


def open_sink(cfg: RerunConfig, run: str, process: str, blueprint: BlueprintFactory | None = None) -> Sink:
    """The sink for one process. ``serve`` in a single process means: log to the local
    default server (the launcher starts that server and hands the others ``connect``)."""
    if cfg.mode == "off" or disabled_by_env():
        return NullSink()
    target = cfg.target
    if cfg.mode == "serve":
        log.warning(
            "rerun: mode serve is for `commcp up`/`commcp demo`; %s connects to %s", process, target or DEFAULT_URL
        )
    return RerunSink("save" if cfg.mode == "save" else "connect", target, run, process, blueprint)
