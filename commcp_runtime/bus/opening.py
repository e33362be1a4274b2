"""Opening a Zenoh session: a stale unix socket cleared first, ``zenoh.open`` on a daemon
thread (a process stopped meanwhile neither waits for it nor leaks the session), and one
line naming the endpoints when it fails."""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
import socket
import stat
import threading
from typing import Any

import zenoh

from commcp_runtime.config.bus import BusConfig, unix_socket_path
from commcp_runtime.errors import BusError

log = logging.getLogger("commcp_runtime.bus")


def clear_stale_socket(endpoint: str) -> None:
    """Before listening on a unix socket: remove its file if it is a socket nothing accepts
    on (left by a process that was killed), refuse if something does or it is no socket."""
    path = unix_socket_path(endpoint)
    if path is None or not os.path.lexists(path):
        return
    if not stat.S_ISSOCK(os.lstat(path).st_mode):
        raise BusError(f"cannot listen on {endpoint}: {path} exists and is not a socket")
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as probe:
        probe.settimeout(1.0)
        try:
            probe.connect(path)
        except (ConnectionRefusedError, FileNotFoundError):
            with contextlib.suppress(FileNotFoundError):
                os.unlink(path)
            log.info("removed the stale unix socket %s", path)
            return
        except OSError as exc:
            raise BusError(f"cannot listen on {endpoint}: {path}: {exc.strerror or exc}") from None
    raise BusError(f"cannot listen on {endpoint}: another process listens on {path}")


class Opening:
    """``zenoh.open`` on a daemon thread (it may wait up to the connect timeout), so that a
    process stopped meanwhile neither waits for it nor leaks the session."""

    def __init__(self, conf: zenoh.Config, loop: asyncio.AbstractEventLoop) -> None:
        self._loop = loop
        self._done: asyncio.Future[None] = loop.create_future()
        self._lock = threading.Lock()
        self._session: Any = None
        self._error: Exception | None = None
        self._finished = self._abandoned = False
        threading.Thread(target=self._run, args=(conf,), name="zenoh-open", daemon=True).start()

    def _run(self, conf: zenoh.Config) -> None:
        session, error = None, None
        try:
            session = zenoh.open(conf)
        except Exception as exc:
            error = exc
        with self._lock:
            self._session, self._error, self._finished = session, error, True
            abandoned = self._abandoned
        if abandoned:
            _close_quietly(session)
            return
        with contextlib.suppress(RuntimeError):  # the loop closed meanwhile
            self._loop.call_soon_threadsafe(self._wake)

    def _wake(self) -> None:
        if not self._done.done():
            self._done.set_result(None)

    async def wait(self) -> Any:
        await asyncio.shield(self._done)
        if self._error is not None:
            raise self._error
        return self._session

    def abandon(self) -> None:
        with self._lock:
            self._abandoned = True
            session = self._session if self._finished else None
        _close_quietly(session)


def _close_quietly(session: Any) -> None:
    if session is not None:
        with contextlib.suppress(Exception):
            session.close()


def open_error(config: BusConfig, exc: Exception) -> str:
    """One line for a failed ``zenoh.open``, naming the endpoints."""
    text = " ".join(str(exc).split())
    text = text.split(" at /", 1)[0]  # Zenoh appends the Rust source location
    if config.waits_for_connect and "Unable to connect" in text:
        refused = (
            f", and does it accept the certificate or credentials of {config.zenoh_config} (bus.zenoh_config)?"
            if config.zenoh_config
            else "?"
        )
        return (
            f"cannot connect to {', '.join(config.connect)}: nothing answered within "
            f"{config.connect_timeout_s:g} s (bus.connect_timeout_s); is the process that "
            f"listens there running{refused}"
        )
    endpoints = (
        f"listen {', '.join(config.listen)}; " if config.mode != "client" else ""
    ) + f"connect {', '.join(config.connect) or '-'}"
    return f"cannot open a Zenoh session ({config.mode}, {endpoints}): {text}"
