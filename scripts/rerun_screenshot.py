"""Screenshot of the Rerun web viewer showing a recording, in headless Chromium.

    python scripts/rerun_screenshot.py run.rrd docs/rerun-live.png [--wait 150]
    python scripts/rerun_screenshot.py 'http://127.0.0.1:9090/?url=...' out.png   # a live viewer

Serves ``run.rrd`` with ``rerun --serve-web`` (gRPC 19876, web 19090 on loopback), or takes
the URL of a running web viewer (what ``commcp up --rerun serve`` prints), opens
the viewer in headless Chromium with software WebGL (SwiftShader), waits ``--wait`` real
seconds (the viewer must load, then ingest the recording; ``--screenshot`` alone fires
before the WebAssembly app has drawn anything) and captures the page over the DevTools
protocol. Needs ``chromium`` on PATH (``apt-get install chromium``); not part of the
install. Standard library only (a minimal WebSocket client for the one request).
"""

from __future__ import annotations

import argparse
import base64
import json
import os
import shutil
import socket
import struct
import subprocess
import sys
import tempfile
import time
import urllib.parse
import urllib.request
from pathlib import Path

FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--use-gl=angle",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--ignore-gpu-blocklist",
]


class DevTools:
    """One page's DevTools WebSocket: send a command, read frames until its reply."""

    def __init__(self, port: int) -> None:
        page = self._page(port)
        path = page["webSocketDebuggerUrl"].split(str(port), 1)[1]
        self.sock = socket.create_connection(("127.0.0.1", port))
        key = base64.b64encode(os.urandom(16)).decode()
        self.sock.sendall(
            f"GET {path} HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
            f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n\r\n".encode()
        )
        head = b""
        while b"\r\n\r\n" not in head:
            head += self.sock.recv(4096)
        self.buf = head.split(b"\r\n\r\n", 1)[1]

    @staticmethod
    def _page(port: int) -> dict[str, str]:
        for _ in range(120):
            try:
                tabs = json.load(urllib.request.urlopen(f"http://127.0.0.1:{port}/json", timeout=2))
                return next(t for t in tabs if t["type"] == "page")
            except (OSError, StopIteration):
                time.sleep(0.5)
        raise RuntimeError("chromium's DevTools endpoint never answered")

    def _exact(self, n: int) -> bytes:
        while len(self.buf) < n:
            self.buf += self.sock.recv(1 << 20)
        out, self.buf = self.buf[:n], self.buf[n:]
        return out

    def _message(self) -> dict[str, object]:
        data = b""
        while True:
            b0, b1 = self._exact(2)
            n = b1 & 0x7F
            if n == 126:
                n = struct.unpack(">H", self._exact(2))[0]
            elif n == 127:
                n = struct.unpack(">Q", self._exact(8))[0]
            data += self._exact(n)
            if b0 & 0x80:
                reply: dict[str, object] = json.loads(data)
                return reply

    def call(self, ident: int, method: str, params: dict[str, object]) -> dict[str, object]:
        payload, mask = json.dumps({"id": ident, "method": method, "params": params}).encode(), os.urandom(4)
        n = len(payload)
        size = bytes([0x80 | n]) if n < 126 else bytes([0x80 | 126]) + struct.pack(">H", n)
        self.sock.sendall(b"\x81" + size + mask + bytes(b ^ mask[i % 4] for i, b in enumerate(payload)))
        while True:
            msg = self._message()
            if msg.get("id") == ident:
                return msg


def rerun_cli() -> str:
    """The viewer binary itself (the ``rerun`` entry point is a wrapper that would outlive
    a terminate)."""
    try:
        import rerun_cli as package

        binary = Path(package.__file__).parent / "rerun"
        if binary.is_file():
            return str(binary)
    except ImportError:
        pass
    found = shutil.which("rerun", path=str(Path(sys.executable).parent)) or shutil.which("rerun")
    if not found:
        raise SystemExit("rerun CLI not found (pip install rerun-sdk)")
    return found


def shoot(source: str, out: Path, wait_s: float, size: str) -> None:
    grpc, web, devtools = 19876, 19090, 19222
    server = None
    url = source
    if not source.startswith("http"):
        server = subprocess.Popen(
            [rerun_cli(), "--serve-web", "--port", str(grpc), "--web-viewer-port", str(web), source],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        url = f"http://127.0.0.1:{web}/?url=" + urllib.parse.quote(f"rerun+http://127.0.0.1:{grpc}/proxy", safe="")
        time.sleep(5)
    profile = tempfile.mkdtemp()
    browser = None
    try:
        browser = subprocess.Popen(
            ["chromium", *FLAGS, f"--user-data-dir={profile}", f"--window-size={size}",
             f"--remote-debugging-port={devtools}", url],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )  # fmt: skip
        page = DevTools(devtools)
        time.sleep(wait_s)
        reply = page.call(1, "Page.captureScreenshot", {"format": "png"})
        result = reply["result"]
        assert isinstance(result, dict)
        out.write_bytes(base64.b64decode(result["data"]))
        print(f"wrote {out}")
    finally:
        for proc in (browser, server):
            if proc is not None:
                proc.terminate()
                proc.wait(10)
        shutil.rmtree(profile, ignore_errors=True)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("source", help="a .rrd file, or the URL of a running web viewer")
    p.add_argument("out", type=Path)
    p.add_argument("--wait", type=float, default=150.0, help="real seconds before the capture")
    p.add_argument("--size", default="1600,1000", help="window size, W,H")
    args = p.parse_args()
    if not args.source.startswith("http") and not Path(args.source).is_file():
        raise SystemExit(f"error: no recording at {args.source}")
    shoot(args.source, args.out, args.wait, args.size)


if __name__ == "__main__":
    main()
