"""``python -m commcp_apps.viz.serve``: the run's Rerun gRPC server and web viewer.

``commcp up --rerun serve`` starts this as one extra child (never the primary); the other
processes log into it with ``rerun.mode=connect rerun.target=<grpc url>``. It runs the
Rerun CLI's server (``rerun --serve-web --bind 127.0.0.1``: loopback only), prints the web
viewer's URL once the server says it listens, and serves until SIGINT / SIGTERM, then stops
the server. The layout is the sim's blueprint, which the sim sends when it connects. A
server that cannot start is a warning: the process exits 0 and the run goes on without a viewer.
"""

from __future__ import annotations

import argparse
import logging
import queue
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
import urllib.parse
from collections.abc import Sequence
from pathlib import Path
from typing import IO

log = logging.getLogger("viz")
LOOPBACK = "127.0.0.1"
GRPC_LINE = re.compile(r"Listening for gRPC connections on 127\.0\.0\.1:(\d+)")
WEB_LINE = re.compile(r"Hosting a web-viewer at http://127\.0\.0\.1:(\d+)")


def grpc_url(port: int, host: str = "127.0.0.1") -> str:
    return f"rerun+http://{host}:{port}/proxy"


def web_url(web_port: int, grpc: str, host: str = "127.0.0.1") -> str:
    return f"http://{host}:{web_port}/?url={urllib.parse.quote(grpc, safe='')}"


def parse(argv: Sequence[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(
        prog="python -m commcp_apps.viz.serve", description="Rerun gRPC server + web viewer for one CommCP run"
    )
    p.add_argument("--grpc-port", type=int, default=9876, help="gRPC port the processes log into")
    p.add_argument("--web-port", type=int, default=9090, help="HTTP port of the web viewer")
    p.add_argument("--memory-limit", default="2GiB", help="how much the server keeps for late viewers")
    p.add_argument("--start-timeout", type=float, default=30.0, help="seconds the server has to say its ports")
    return p.parse_args(argv)


def rerun_binary() -> str:
    """The viewer binary of the rerun-sdk package itself (its ``rerun`` entry point is a
    wrapper that would outlive a terminate), else a ``rerun`` next to ``sys.executable`` or on PATH."""
    try:
        import rerun_cli

        binary = Path(rerun_cli.__file__).parent / "rerun"
        if binary.is_file():
            return str(binary)
    except ImportError:
        pass
    found = shutil.which("rerun", path=str(Path(sys.executable).parent)) or shutil.which("rerun")
    if not found:
        raise FileNotFoundError("the rerun CLI (pip install rerun-sdk)")
    return found


def server_argv(args: argparse.Namespace) -> list[str]:
    """The Rerun CLI's gRPC server and web viewer, on loopback only (``--bind``; the SDK's
    ``serve_grpc`` / ``serve_web_viewer`` take no address and listen on every interface)."""
    return [
        rerun_binary(),
        "--serve-web",
        "--bind",
        LOOPBACK,
        "--port",
        str(args.grpc_port),
        "--web-viewer-port",
        str(args.web_port),
        "--server-memory-limit",
        args.memory_limit,
    ]


def serve(args: argparse.Namespace, stop: threading.Event) -> int:
    from commcp_apps.orphans import child_hook

    argv = server_argv(args)  # dies with this process, even on SIGKILL (commcp_apps.orphans)
    server = subprocess.Popen(
        argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, preexec_fn=child_hook()
    )
    try:
        assert server.stderr is not None
        ports = ports_from(server.stderr, args.start_timeout)
        if len(ports) < 2:
            code = server.poll()
            raise RuntimeError(f"the rerun server did not start ({'exit code ' + str(code) if code else 'no ports'})")
        url = grpc_url(ports["grpc"])  # the ports it bound (the asked ones; port 0: its own choice)
        print(f"Rerun web viewer: {web_url(ports['web'], url)}  (gRPC {url})", flush=True)
        while not stop.wait(0.5):
            if server.poll() is not None:
                log.warning(
                    "rerun: the viewer's server exited (code %s); the run goes on without it", server.returncode
                )
                return 0
        return 0
    finally:
        _stop(server)


def ports_from(log_lines: IO[str], timeout_s: float) -> dict[str, int]:
    """The gRPC and web ports a Rerun server's log names (``grpc``, ``web``), waiting at most
    ``timeout_s`` even when it prints nothing: a thread reads the log, to its end, so that the
    server never blocks on it."""
    lines: queue.Queue[str | None] = queue.Queue()

    def drain() -> None:
        for line in log_lines:
            lines.put(line)
        lines.put(None)

    threading.Thread(target=drain, daemon=True).start()
    ports: dict[str, int] = {}
    deadline = time.monotonic() + timeout_s
    while len(ports) < 2 and (left := deadline - time.monotonic()) > 0:
        try:
            line = lines.get(timeout=left)
        except queue.Empty:
            break
        if line is None:
            break
        for name, pattern in (("grpc", GRPC_LINE), ("web", WEB_LINE)):
            if match := pattern.search(line):
                ports[name] = int(match.group(1))
    return ports


def _stop(server: subprocess.Popen[str]) -> None:
    if server.poll() is None:
        server.terminate()
        try:
            server.wait(10)
        except subprocess.TimeoutExpired:
            server.kill()
            server.wait(10)


def main(argv: Sequence[str] | None = None) -> int:
    logging.basicConfig(
        level="INFO", format="%(asctime)s %(levelname).1s viewer %(name)s: %(message)s", datefmt="%H:%M:%S"
    )
    args = parse(argv)
    stop = threading.Event()
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: stop.set())
    try:
        return serve(args, stop)
    except Exception as exc:  # a viewer that cannot start must not fail the run
        log.warning("rerun: no viewer (%s: %s); the run goes on without one", type(exc).__name__, exc)
        return 0


if __name__ == "__main__":
    sys.exit(main())
