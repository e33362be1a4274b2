"""``python -m commcp_apps.viz.serve``: the run's Rerun gRPC server and web viewer.

``commcp up --rerun serve`` starts this as one extra child (never the primary); the other
processes log into it with ``rerun.mode=connect rerun.target=<grpc url>``. It prints the
web viewer's URL and serves until SIGINT / SIGTERM. A server that cannot start is a
warning: the process exits 0 and the run goes on without a viewer.
"""

from __future__ import annotations

import argparse
import logging
import signal
import sys
import threading
import urllib.parse
from collections.abc import Sequence

log = logging.getLogger("viz")


def grpc_url(port: int, host: str = "127.0.0.1") -> str:
    return f"rerun+http://{host}:{port}/proxy"


def web_url(web_port: int, grpc: str, host: str = "127.0.0.1") -> str:
    return f"http://{host}:{web_port}/?url={urllib.parse.quote(grpc, safe='')}"


def parse(argv: Sequence[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(
        prog="python -m commcp_apps.viz.serve", description="Rerun gRPC server + web viewer for one CommCP run"
    )
    p.add_argument("--run", default="run0", help="run id (the recording id)")
    p.add_argument("--grpc-port", type=int, default=9876, help="gRPC port the processes log into")
    p.add_argument("--web-port", type=int, default=9090, help="HTTP port of the web viewer")
    p.add_argument("--robots", default="", help="robot ids for the default blueprint, e.g. r0,r1")
    p.add_argument("--memory-limit", default="2GiB", help="how much the server keeps for late viewers")
    return p.parse_args(argv)


def serve(args: argparse.Namespace, stop: threading.Event) -> int:
    import rerun as rr

    rr.init("commcp", recording_id=args.run, spawn=False, send_properties=False)
    from commcp_runtime.viz import blueprint

    robots = [r for r in args.robots.split(",") if r]
    layout = blueprint.build(robots, None) if robots else None
    url = rr.serve_grpc(grpc_port=args.grpc_port, server_memory_limit=args.memory_limit, default_blueprint=layout)
    rr.serve_web_viewer(web_port=args.web_port, open_browser=False, connect_to=url)
    print(f"Rerun web viewer: {web_url(args.web_port, url)}  (gRPC {url})", flush=True)
    stop.wait()
    return 0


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
