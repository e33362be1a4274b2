"""Shared fixtures: a bus endpoint of the test's own, child processes that are always stopped."""

from __future__ import annotations

import contextlib
import copy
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


# The fast lane's tests that may open a Zenoh session in the test process: the bus' own
# tests and those about the transport itself. Every other test talks through tests/fakes'
# MemoryBus, or is marked slow (a whole process over Zenoh is an end-to-end test).
ZENOH_TESTS = (
    "tests/commcp_runtime/test_bus.py",
    "tests/commcp_runtime/test_bus_faults.py",
    "tests/fakes/test_conformance.py",
    "tests/inference_worker/test_footprint.py",  # shared memory in the transport
    "tests/security/",
    "tests/deploy/",
)


@pytest.fixture(autouse=True)
def _zenoh_only_where_allowed(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch) -> None:
    """A fast-lane test outside ``ZENOH_TESTS`` that opens a Zenoh session fails, naming the way out."""
    path = Path(str(request.node.fspath)).resolve().relative_to(ROOT).as_posix()
    if request.node.get_closest_marker("slow") or path.startswith(ZENOH_TESTS):
        return
    import zenoh

    def refuse(*_args: Any, **_kwargs: Any) -> Any:
        raise AssertionError(
            f"{path} opens a Zenoh session in the fast lane: use tests/fakes' MemoryBus, or mark the test slow"
        )

    monkeypatch.setattr(zenoh, "open", refuse)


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


@pytest.fixture(scope="session")
def benchmark_data(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The default benchmark (``data/mmeqa`` of the checkout when it has one), else generated
    once per session as ``eval run`` would generate it (70 test + 20 calibration scenes, the
    default seed): tests that only read it need not generate it each. ``eval run``'s own
    generation of a missing benchmark is run by tests/test_doc_commands.py's README block."""
    data = ROOT / "data" / "mmeqa"
    if (data / "test").is_dir():
        return data
    from commcp_apps.evaluation.cli import ensure_benchmark

    data = tmp_path_factory.mktemp("benchmark") / "mmeqa"
    ensure_benchmark(data, "test")
    return data


class Episodes:
    """``commcp up`` episodes that tests share: each distinct argument list runs once a
    session (an episode is a function of its arguments: tests/test_end_to_end.py checks
    that), and every test gets its own copy of the result."""

    def __init__(self, factory: pytest.TempPathFactory) -> None:
        self._factory = factory
        self._runs: dict[tuple[str, ...], tuple[dict[str, Any], str]] = {}

    def up(self, *args: str) -> tuple[dict[str, Any], str]:
        from tests.test_end_to_end import up

        if args not in self._runs:
            self._runs[args] = up(self._factory.mktemp("episode"), *args)
        result, log = self._runs[args]
        return copy.deepcopy(result), log


@pytest.fixture(scope="session")
def episodes(tmp_path_factory: pytest.TempPathFactory) -> Episodes:
    return Episodes(tmp_path_factory)
