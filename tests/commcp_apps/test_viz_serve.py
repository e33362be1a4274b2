"""``commcp up --rerun serve``'s viewer process: the Rerun CLI's server on loopback only, its
ports read from its log (bounded even when it prints nothing), stopped with the process."""

from __future__ import annotations

import io
import os
import re
import signal
import time

import psutil
import pytest

from commcp_apps.viz.serve import ports_from
from tests.conftest import Children

URL = re.compile(r"Rerun web viewer: http://127\.0\.0\.1:(\d+)/\?url=rerun%2Bhttp%3A%2F%2F127\.0\.0\.1%3A(\d+)")


def test_a_server_that_prints_nothing_is_given_up_on_at_the_deadline() -> None:
    read, write = os.pipe()  # the write end stays open and silent: a readline would block for ever
    log = os.fdopen(read, "r")
    try:
        start = time.monotonic()
        assert ports_from(log, 0.5) == {}
        assert time.monotonic() - start < 3.0
    finally:
        os.close(write)  # the reading thread sees the end of the log and lets go of it; then it closes
        log.close()


def test_the_ports_are_read_from_the_servers_log() -> None:
    log = io.StringIO(
        "[2026] INFO Listening for gRPC connections on 127.0.0.1:41001\n"
        "noise\n[2026] INFO Hosting a web-viewer at http://127.0.0.1:41002\n"
    )
    assert ports_from(log, 5.0) == {"grpc": 41001, "web": 41002}
    assert ports_from(io.StringIO("exited\n"), 5.0) == {}  # its log ended: no wait


@pytest.mark.timeout(120)
def test_the_viewer_listens_on_loopback_only_and_its_server_stops_with_it(children: Children) -> None:
    proc = children.start("-m", "commcp_apps.viz.serve", "--grpc-port", "0", "--web-port", "0")
    assert proc.stdout is not None
    line = proc.stdout.readline().decode()
    match = URL.search(line)
    assert match, (line, proc.stderr.read().decode() if proc.poll() is not None and proc.stderr else "")
    web, grpc = int(match[1]), int(match[2])
    (server,) = psutil.Process(proc.pid).children()
    listening = {(c.laddr.ip, c.laddr.port) for c in server.net_connections("inet") if c.status == psutil.CONN_LISTEN}
    assert {("127.0.0.1", web), ("127.0.0.1", grpc)} <= listening, listening
    assert all(ip == "127.0.0.1" for ip, _ in listening), listening
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(30) == 0
    assert not server.is_running() or server.status() == psutil.STATUS_ZOMBIE
