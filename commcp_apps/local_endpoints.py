"""Endpoints of a local run: Unix sockets in a private directory, no TCP port.

:func:`local_hub` is a Unix socket path in a private (0700) directory the launcher made,
which the listening process binds itself, and every other process of the run listens on a
socket of its own beside it (:func:`local_peer`), so no other local user can join the
run's Zenoh network.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

from commcp_runtime.config.bus import UNIX_PATH_MAX, UNIXSOCK, unix_socket_path
from commcp_runtime.errors import CommCPError


def local_hub(directory: Path, name: str = "hub") -> str:
    """A Unix-socket Zenoh endpoint in ``directory`` (bound by whoever listens on it)."""
    return unix_endpoint(directory / f"{name}.sock")


def local_peer(hub: str, name: str) -> str:
    """The endpoint the local run's process ``name`` listens on: a Unix socket beside the
    run's ``hub`` (``<dir>/<hub>-<name>.sock``), so only the directory's owner can connect."""
    path = unix_socket_path(hub)
    if path is None:
        raise CommCPError(f"{hub} is not a unixsock-stream/ endpoint: a local run's processes listen beside it")
    hub_path = Path(path)
    return unix_endpoint(hub_path.with_name(f"{hub_path.stem}-{name}.sock"))


def unix_endpoint(path: Path) -> str:
    """``unixsock-stream/<path>``; CommCPError when ``path`` is too long for a Unix socket."""
    size = len(os.fsencode(path))
    if size > UNIX_PATH_MAX:
        raise CommCPError(
            f"socket path {path} is too long for a Unix socket ({size} bytes, at most {UNIX_PATH_MAX}); "
            "set TMPDIR to a shorter directory"
        )
    return f"{UNIXSOCK}{path}"


@contextlib.contextmanager
def socket_dir() -> Iterator[Path]:
    """A short private directory for a run's Unix sockets, removed afterwards."""
    path = Path(tempfile.mkdtemp(prefix="commcp-"))
    try:
        yield path
    finally:
        shutil.rmtree(path, ignore_errors=True)
