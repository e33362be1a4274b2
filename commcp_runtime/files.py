"""Files a run writes: results, records, reports, manifests.

A whole file is written under a temporary name in its own directory, fsynced and renamed
over the target (:func:`write_atomic`), so a reader sees the old file or the new one, never
a 0-byte or half-written one. A line appended to a record file is written whole or not at
all (:func:`append_text`). Every ``OSError`` (a full disk, a read-only or missing directory)
becomes a :class:`CommCPError` naming the path and the system's reason, which a command
prints as one line and exits 2 (:func:`commcp_runtime.command.run`).
"""

from __future__ import annotations

import contextlib
import os
import secrets
import weakref
from collections.abc import Iterator
from pathlib import Path
from typing import TextIO

from commcp_runtime.errors import CommCPError


@contextlib.contextmanager
def disk_errors(path: Path | str, verb: str = "write") -> Iterator[None]:
    """Turn an ``OSError`` in the block into ``CommCPError("cannot <verb> <path>: <reason>")``."""
    try:
        yield
    except OSError as exc:
        raise CommCPError(f"cannot {verb} {path}: {exc.strerror or exc}") from exc


def write_atomic(path: Path | str, data: str | bytes) -> None:
    """``path`` holds exactly ``data`` (text as UTF-8), or, on an error, what it held before."""
    path = Path(path)
    blob = data.encode("utf-8") if isinstance(data, str) else data
    with disk_errors(path):
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp")
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)  # the umask applies, as for open()
        try:
            try:
                with contextlib.suppress(FileNotFoundError):
                    os.fchmod(fd, os.stat(path).st_mode & 0o7777)  # a replaced file keeps its mode
                _write_all(fd, blob)
                os.fsync(fd)
            finally:
                os.close(fd)
            os.replace(tmp, path)
        except BaseException:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
            raise


def append_text(path: Path | str, text: str) -> None:
    """Append ``text`` to ``path`` whole: on an error the file is cut back to its old length
    (and removed if this call created it)."""
    path = Path(path)
    with disk_errors(path):
        path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o666)
        try:
            start = os.lseek(fd, 0, os.SEEK_END)
            try:
                _write_all(fd, text.encode("utf-8"))
            except OSError:
                with contextlib.suppress(OSError):
                    if start == 0:
                        os.unlink(path)
                    else:
                        os.ftruncate(fd, start)
                raise
        finally:
            os.close(fd)


_LOG_ERRORS: weakref.WeakKeyDictionary[TextIO, CommCPError] = weakref.WeakKeyDictionary()


def write_log_line(log: TextIO, line: str) -> None:
    """``line`` into ``log``, flushed. A line the disk cannot take is dropped, so the child
    whose output it is never blocks on its pipe; the first error is kept for :func:`log_error`."""
    try:
        log.write(line)
        log.flush()
    except OSError as exc:
        _LOG_ERRORS.setdefault(log, CommCPError(f"cannot write {log.name}: {exc.strerror or exc}"))


def log_error(log: TextIO) -> CommCPError | None:
    """The first write to ``log`` that failed, as the one-line error to stop on (None: none did)."""
    return _LOG_ERRORS.get(log)


def close_log(log: TextIO) -> None:
    """Close ``log``; what it could not flush is already counted by :func:`log_error`."""
    try:
        log.close()
    except OSError as exc:
        _LOG_ERRORS.setdefault(log, CommCPError(f"cannot write {log.name}: {exc.strerror or exc}"))


def _write_all(fd: int, blob: bytes) -> None:
    view = memoryview(blob)
    while view:
        view = view[os.write(fd, view) :]


__all__ = ["append_text", "close_log", "disk_errors", "log_error", "write_atomic", "write_log_line"]
