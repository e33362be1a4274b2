"""Process lifecycle shared by every ``commcp`` process: logging, signals, clean exit."""

from __future__ import annotations

import asyncio
import logging
import os
import signal
import sys
from collections.abc import Awaitable, Callable
from pathlib import Path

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

    profiler = cProfile.Profile()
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
    try:
        return await task
    except asyncio.CancelledError:
        return 0 if stopped else 1
    except CommCPError as exc:
        log.error("%s", exc)
        return 2
    finally:
        for signum in (signal.SIGINT, signal.SIGTERM):
            loop.remove_signal_handler(signum)
