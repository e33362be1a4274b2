"""scripts/rerun_screenshot.py's wait for the Rerun server's ports: bounded even when the
server prints nothing, and read from the lines it does print."""

from __future__ import annotations

import importlib.util
import io
import os
import sys
import time
from types import ModuleType

from tests.conftest import ROOT


def script() -> ModuleType:
    spec = importlib.util.spec_from_file_location("rerun_screenshot", ROOT / "scripts" / "rerun_screenshot.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("rerun_screenshot", module)
    spec.loader.exec_module(module)
    return module


def test_a_server_that_prints_nothing_is_given_up_on_at_the_deadline() -> None:
    read, write = os.pipe()  # the write end stays open and silent: a readline would block for ever
    log = os.fdopen(read, "r")
    try:
        start = time.monotonic()
        assert script().ports_from(log, 0.5) == {}
        assert time.monotonic() - start < 3.0
    finally:
        os.close(write)  # the reading thread sees the end of the log and lets go of it; then it closes
        log.close()


def test_the_ports_are_read_from_the_servers_log() -> None:
    log = io.StringIO(
        "[2026] INFO Listening for gRPC connections on 127.0.0.1:41001\n"
        "noise\n[2026] INFO Hosting a web-viewer at http://127.0.0.1:41002\n"
    )
    assert script().ports_from(log, 5.0) == {"grpc": 41001, "web": 41002}
    assert script().ports_from(io.StringIO("exited\n"), 5.0) == {}  # its log ended: no wait
