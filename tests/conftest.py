"""Shared fixtures: a bus endpoint of the test's own, child processes that are always stopped."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from commcp_apps.launcher import local_hub, socket_dir

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture
def endpoint() -> Iterator[str]:
    """A Unix-socket Zenoh endpoint in a fresh directory: whoever listens on it binds it,
    so parallel tests never race for a port."""
    with socket_dir() as sockets:
        yield local_hub(sockets)


def stop_process_groups(procs: list[subprocess.Popen[Any]], grace_s: float = 5.0) -> None:
    """SIGTERM every still running process' group, then SIGKILL those not gone in ``grace_s``."""
    for proc in procs:
        if proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):  # it exited since the poll
                os.killpg(proc.pid, signal.SIGTERM)
    for proc in procs:
        try:
            proc.wait(timeout=grace_s)
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=grace_s)


class Children:
    """Start child processes; every one is stopped (SIGTERM then SIGKILL) at teardown."""

    def __init__(self) -> None:
        self.procs: list[subprocess.Popen[bytes]] = []

    def start(self, *args: str, env: dict[str, str] | None = None) -> subprocess.Popen[bytes]:
        proc = subprocess.Popen(
            [sys.executable, *args],
            cwd=ROOT,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            env={**os.environ, "PYTHONUNBUFFERED": "1", **(env or {})},
            start_new_session=True,
        )
        self.procs.append(proc)
        return proc

    def stop_all(self) -> None:
        stop_process_groups(self.procs)
        for proc in self.procs:
            for stream in (proc.stdout, proc.stderr):
                if stream is not None:
                    stream.close()


@pytest.fixture
def children() -> Iterator[Children]:
    kids = Children()
    try:
        yield kids
    finally:
        kids.stop_all()


@pytest.fixture(scope="session")
def tiny_vlm(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A tiny random LLaVA-style model directory (tests/tiny_vlm.py), built once per session."""
    pytest.importorskip("torch")
    from tests.tiny_vlm import build_tiny_vlm

    return build_tiny_vlm(tmp_path_factory.mktemp("tiny-vlm"))
