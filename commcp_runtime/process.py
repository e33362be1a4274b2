"""Process lifecycle shared by every ``commcp`` process: logging, signals, clean exit."""

from __future__ import annotations

import asyncio
import contextlib
import faulthandler
import logging
import os
import signal
import sys
import time
from collections.abc import Awaitable, Callable
from pathlib import Path
from typing import Any

from commcp_runtime.errors import CommCPError

log = logging.getLogger("commcp")


def setup_logging(level: str = "INFO", name: str = "") -> None:
    fmt = "%(asctime)s %(levelname).1s " + (f"{name} " if name else "") + "%(name)s: %(message)s"
    logging.basicConfig(level=level.upper(), format=fmt, datefmt="%H:%M:%S", stream=sys.stderr)


def run_async(main: Callable[[], Awaitable[int]]) -> int:
    """Run ``main`` until it returns or SIGINT / SIGTERM arrives; then let it clean up.

    A signal cancels the main task, so ``async with Bus`` blocks close their sessions; the
    exit code is 0 for a requested stop, the main's own code otherwise, 2 for a
    CommCPError (printed as one line, no traceback).
    """
    profile_dir = os.environ.get("COMMCP_PROFILE", "")
    if not profile_dir:
        return asyncio.run(_supervise(main))
    # A developer's switch: cProfile the process's main thread (the event loop) into
    # ``$COMMCP_PROFILE/<argv0>-<pid>.prof`` (read it with ``python -m pstats``).
    import cProfile

    # Timed by the loop thread's CPU clock: on a loaded machine wall time would charge the
    # time other processes ran to whatever function was running here. Each read of that
    # clock is a system call, so functions that make many small calls look heavier than
    # they are: confirm a hot spot with a timed micro-benchmark before optimising it.
    profiler = cProfile.Profile(time.thread_time)
    try:
        return profiler.runcall(asyncio.run, _supervise(main))
    finally:
        Path(profile_dir).mkdir(parents=True, exist_ok=True)
        name = "-".join(a.replace("/", "_") for a in sys.argv[1:4] if a and not a.startswith("-")) or "commcp"
        profiler.dump_stats(str(Path(profile_dir) / f"{name}-{os.getpid()}.prof"))


async def _supervise(main: Callable[[], Awaitable[int]]) -> int:
    loop = asyncio.get_running_loop()
    task = asyncio.ensure_future(main())
    stopped = False

    def on_signal(signum: int) -> None:
        nonlocal stopped
        log.info("received %s, shutting down", signal.Signals(signum).name)
        stopped = True
        task.cancel()

    for signum in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(signum, on_signal, signum)
    loop.add_signal_handler(signal.SIGUSR1, dump_state)
    try:
        return await task
    except asyncio.CancelledError:
        # A SIGINT before our handlers were installed reaches asyncio.run's own handler,
        # which cancels this supervisor: a requested stop too. Let main clean up first.
        current = asyncio.current_task()
        interrupted = current is not None and current.cancelling() > 0
        if interrupted and not task.done():
            with contextlib.suppress(asyncio.CancelledError):
                await task
        return 0 if stopped or interrupted else 1
    except CommCPError as exc:
        log.error("%s", exc)
        return 2
    finally:
        for signum in (signal.SIGINT, signal.SIGTERM, signal.SIGUSR1):
            loop.remove_signal_handler(signum)


def dump_state() -> None:
    """SIGUSR1: write every asyncio task's stack and every thread's stack to stderr.

    For a stalled process: the bench sends it to an episode's surviving processes before
    it stops them, so the episode log shows where each one waited. The process goes on.
    """
    tasks = sorted(asyncio.all_tasks(), key=lambda t: t.get_name())
    lines = [f"state dump (SIGUSR1): {len(tasks)} asyncio task(s)"]
    for task in tasks:
        lines.append(f"  task {task.get_name()}: {' -> '.join(_await_chain(task.get_coro())) or 'not started'}")
    print("\n".join(lines), file=sys.stderr, flush=True)
    faulthandler.dump_traceback(file=sys.stderr, all_threads=True)


def _await_chain(coro: Any) -> list[str]:
    """Where a task waits, outermost coroutine first (``get_stack`` shows only one frame)."""
    chain = []
    while coro is not None and getattr(coro, "cr_frame", None) is not None:
        frame = coro.cr_frame
        chain.append(f"{frame.f_code.co_name} ({Path(frame.f_code.co_filename).name}:{frame.f_lineno})")
        coro = coro.cr_await
    return chain
