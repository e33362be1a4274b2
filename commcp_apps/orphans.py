"""Children that die with their supervisor, even when it is killed with SIGKILL (Linux).

A supervisor (``commcp up``, ``eval run``, calibration) starts its children in sessions of
their own, so that it can stop each one's process group; nothing else would tie a child to
its parent. :func:`die_with_parent` asks the kernel (``prctl(PR_SET_PDEATHSIG, SIGKILL)``)
to kill the child when the *thread* that forked it ends. :func:`child_hook` is the
``preexec_fn`` for that: asyncio forks a subprocess in the thread that runs its event
loop, which for every command here is the main thread (``asyncio.run``), so the signal
comes when the supervisor's process ends, however it ends. A loop in another thread gets
no hook (its thread may end before the process): its children are stopped by the
supervisor only. A child whose parent died before the hook ran exits at once.

Forked episode processes (:mod:`commcp_apps.evaluation.prefork`) call
:func:`die_with_parent` themselves: their parent is the fork server, single-threaded,
which exits when the supervisor that started it does (multiprocessing's ``alive`` pipe).
Elsewhere than Linux nothing is asked (the supervisor still stops its children when it
can).
"""

from __future__ import annotations

import ctypes
import functools
import os
import signal
import sys
import threading
from collections.abc import Callable

PR_SET_PDEATHSIG = 1
# Resolved in the parent: a child between fork and exec should not load libraries.
_PRCTL = ctypes.CDLL(None, use_errno=True).prctl if sys.platform.startswith("linux") else None


def die_with_parent(parent: int) -> None:
    """In a child: SIGKILL when its forking thread ends; exit now if ``parent`` is already gone."""
    if _PRCTL is not None:
        _PRCTL(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    if os.getppid() != parent:
        os._exit(1)


def child_hook() -> Callable[[], None] | None:
    """The ``preexec_fn`` tying a child to this process, or None off the main thread / off Linux."""
    if _PRCTL is None or threading.current_thread() is not threading.main_thread():
        return None
    return functools.partial(die_with_parent, os.getpid())
