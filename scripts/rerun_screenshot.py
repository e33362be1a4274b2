"""Screenshot of the Rerun web viewer showing a recording, in headless Chromium.

    python scripts/rerun_screenshot.py run.rrd docs/rerun-live.png
    python scripts/rerun_screenshot.py 'http://127.0.0.1:9090/?url=...' out.png   # a live viewer

Serves ``run.rrd`` with ``rerun --serve-web`` (on loopback ports the server picks itself), or takes
the URL of a running web viewer (what ``commcp up --rerun serve`` prints), opens the viewer
in headless Chromium with software WebGL (SwiftShader; ``--gl llvmpipe`` for Mesa's) and captures the page over the
DevTools protocol once the recording is loaded and shown at its end: the script polls the
viewer's own state (``viewer_state()`` of the page's viewer handle, the Viewer Control
API's state message) until the ``--timeline`` (default ``sim``) has reached the file's own
last time (read with rerun's reader; live: until its end has not moved for ``--settle``
seconds) and the time cursor stands at that end (the project's blueprint follows the
newest data), at most ``--wait`` seconds; then it waits two more seconds for the frame to
be painted. ``--trace FILE`` writes each poll (wall seconds since
the page opened, timeline end and cursor in seconds) as CSV: how far a live viewer lags.
Needs ``chromium`` on PATH (``apt-get install chromium``); not part of the install.
Standard library only (a minimal WebSocket client and protobuf reader).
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
import tempfile
import time
import urllib.parse
import urllib.request
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from commcp_apps.viz.serve import grpc_url, ports_from, rerun_binary, web_url

FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--use-gl=angle",
    "--ignore-gpu-blocklist",
]
# WebGL without a GPU: Chromium's own SwiftShader (what it falls back to on a machine without
# one), or Mesa's llvmpipe through EGL (Debian libegl-mesa0 + libgl1-mesa-dri, which
# scripts/install.sh installs); both draw on the CPU, llvmpipe about twice as fast here.
GL_FLAGS = {
    "swiftshader": ["--use-angle=swiftshader", "--enable-unsafe-swiftshader"],
    "llvmpipe": ["--use-angle=gl-egl"],
}


def start_server(*source: str, timeout_s: float = 30.0) -> tuple[subprocess.Popen[str], int, int]:
    """``rerun --serve-web`` on loopback ports it binds itself (port 0): (the server, its gRPC
    port, its web viewer's port), read from its log; the rest of its log is drained."""
    argv = [rerun_cli(), "--serve-web", "--bind", "127.0.0.1", "--port", "0", "--web-viewer-port", "0", *source]
    server = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    assert server.stderr is not None
    ports = ports_from(server.stderr, timeout_s)
    if len(ports) < 2:
        server.kill()
        raise SystemExit(f"error: the Rerun server did not say its ports in {timeout_s:g} s")
    return server, ports["grpc"], ports["web"]


def start_browser(
    profile: str, size: str, url: str, gl: str = "swiftshader", timeout_s: float = 30.0
) -> tuple[subprocess.Popen[bytes], int]:
    """Headless Chromium on ``url`` with its DevTools on a port it binds itself (port 0):
    (the browser, that port, read from ``DevToolsActivePort`` in its profile). ``gl``: a key of
    :data:`GL_FLAGS`, the software rasterizer of its WebGL."""
    argv = ["chromium", *FLAGS, *GL_FLAGS[gl], f"--user-data-dir={profile}", f"--window-size={size}"]
    argv.append("--remote-debugging-port=0")
    browser = subprocess.Popen([*argv, url], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    active = Path(profile) / "DevToolsActivePort"
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        first = active.read_text().split("\n", 1)[0] if active.is_file() else ""
        if first.isdigit():
            return browser, int(first)
        time.sleep(0.1)
    browser.kill()
    raise SystemExit(f"error: chromium did not open its DevTools port in {timeout_s:g} s")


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
    a terminate): :func:`commcp_apps.viz.serve.rerun_binary`."""
    try:
        return rerun_binary()
    except FileNotFoundError as exc:
        raise SystemExit(f"error: {exc} was not found") from None


def _varint(data: bytes, i: int) -> tuple[int, int]:
    value = shift = 0
    while True:
        byte = data[i]
        i += 1
        value |= (byte & 0x7F) << shift
        shift += 7
        if byte < 0x80:
            return value, i


def fields(data: bytes) -> list[tuple[int, int | bytes]]:
    """The (field number, value) pairs of one protobuf message: varints and fixed ints as
    ints, length-delimited fields as bytes (to be read as a message or a string)."""
    out: list[tuple[int, int | bytes]] = []
    i = 0
    while i < len(data):
        key, i = _varint(data, i)
        number, wire = key >> 3, key & 7
        if wire == 0:
            value, i = _varint(data, i)
            out.append((number, value))
        elif wire == 2:
            n, i = _varint(data, i)
            out.append((number, data[i : i + n]))
            i += n
        elif wire in (1, 5):
            n = 8 if wire == 1 else 4
            out.append((number, int.from_bytes(data[i : i + n], "little", signed=True)))
            i += n
        else:
            raise ValueError(f"protobuf wire type {wire}")
    return out


def _sub(data: bytes, number: int) -> list[bytes]:
    return [v for n, v in fields(data) if n == number and isinstance(v, bytes)]


def _int(data: bytes, number: int) -> int:
    return next((v for n, v in fields(data) if n == number and isinstance(v, int)), 0)


@dataclass(frozen=True)
class Shown:
    """One recording's ``timeline`` in the viewer: its data's end and the time cursor (ns)."""

    end: int | None
    cursor: int | None


def shown(state: bytes, timeline: str) -> Shown:
    """Read ``GetStateResponse`` (rerun 0.41: recordings = 3; a recording's timelines = 2,
    each a name (1.1) and a time range (3: start 1, end 2); its cursor = 3, a timeline name
    (1.1) and a time (3.1))."""
    for recording in _sub(state, 3):
        end = cursor = None
        for line in _sub(recording, 2):
            if any(_sub(name, 1) == [timeline.encode()] for name in _sub(line, 1)):
                end = next((_int(r, 2) for r in _sub(line, 3)), None)
        for cur in _sub(recording, 3):
            if any(_sub(name, 1) == [timeline.encode()] for name in _sub(cur, 1)):
                cursor = next((_int(t, 1) for t in _sub(cur, 3)), None)
        if end is not None:
            return Shown(end, cursor)
    return Shown(None, None)


RENDERER_JS = (
    "(() => { const gl = document.createElement('canvas').getContext('webgl2'); if (!gl) return 'no WebGL 2';"
    " const info = gl.getExtension('WEBGL_debug_renderer_info');"
    " return gl.getParameter(info ? info.UNMASKED_RENDERER_WEBGL : gl.RENDERER); })()"
)


class Viewer:
    """The viewer in the page: its state, polled until the recording is loaded and shown at its end."""

    def __init__(self, page: DevTools, timeline: str, trace: Path | None) -> None:
        self.page, self.timeline, self.ident = page, timeline, 100
        self.start = time.monotonic()
        self.trace = trace.open("w") if trace else None
        if self.trace:
            self.trace.write("epoch_s,wall_s,end_s,cursor_s\n")

    def state(self) -> Shown:
        self.ident += 1
        expr = "window._handle ? Array.from(window._handle.viewer_state()).join(',') : ''"
        reply = self.page.call(self.ident, "Runtime.evaluate", {"expression": expr, "returnByValue": True})
        result = reply.get("result")
        value = result.get("result", {}).get("value", "") if isinstance(result, dict) else ""
        now = shown(bytes(int(b) for b in value.split(",")), self.timeline) if value else Shown(None, None)
        if self.trace:
            sec = [f"{t / 1e9:.3f}" if t is not None else "" for t in (now.end, now.cursor)]
            self.trace.write(f"{time.time():.2f},{time.monotonic() - self.start:.2f},{sec[0]},{sec[1]}\n")
            self.trace.flush()
        return now

    def webgl_renderer(self) -> str:
        """The page's WebGL renderer, as WebGL reports it (which rasterizer draws the viewer)."""
        self.ident += 1
        reply = self.page.call(self.ident, "Runtime.evaluate", {"expression": RENDERER_JS, "returnByValue": True})
        result = reply.get("result")
        return str(result.get("result", {}).get("value", "?")) if isinstance(result, dict) else "?"

    def settle(self, wait_s: float, settle_s: float, expect: int | None = None, poll_s: float = 1.0) -> Shown:
        """Poll until the timeline's end reached ``expect`` (a file's own end) or, live, has
        not moved for ``settle_s``, and the cursor is there, or ``wait_s`` passed; the last state."""
        last, since = Shown(None, None), time.monotonic()
        while True:
            now = self.state()
            if now.end != last.end:
                last, since = now, time.monotonic()
            if expect is not None:
                loaded = now.end is not None and now.end >= expect
            else:
                loaded = now.end is not None and time.monotonic() - since >= settle_s
            if (loaded and now.cursor == now.end) or time.monotonic() - self.start >= wait_s:
                return now
            time.sleep(poll_s)


def recording_end(path: str, timeline: str) -> int | None:
    """The last time (ns) on ``timeline`` in a saved recording, read with rerun's own
    reader (None without the rerun package or data on that timeline)."""
    try:
        from rerun.chunk import RrdReader
    except ImportError:
        return None
    ends = []
    for chunk in RrdReader(path).stream().to_chunks():
        if timeline in chunk.timeline_names:
            batch = chunk.to_record_batch()
            ends += [v for v in batch.column(timeline).cast("int64").to_pylist() if v is not None]
    return max(ends) if ends else None


def shoot(source: str, out: Path, wait_s: float, size: str, settle_s: float = 8.0, **opts: Any) -> Shown:
    server = None
    url = source
    if not source.startswith("http"):
        server, grpc, web = start_server(source)
        url = web_url(web, grpc_url(grpc))
    profile = tempfile.mkdtemp()
    browser = None
    try:
        browser, devtools = start_browser(profile, size, url, opts.get("gl", "swiftshader"))
        viewer = Viewer(DevTools(devtools), opts.get("timeline", "sim"), opts.get("trace"))
        print(f"WebGL: {viewer.webgl_renderer()}", flush=True)
        expect = None if source.startswith("http") else recording_end(source, viewer.timeline)
        last = viewer.settle(wait_s, settle_s, expect)
        time.sleep(2.0)  # the frame of the last state painted
        seconds = [f"{t / 1e9:.1f} s" if t is not None else "-" for t in (last.cursor, last.end)]
        print(f"shown: {seconds[0]} of {seconds[1]} after {time.monotonic() - viewer.start:.0f} s", flush=True)
        reply = viewer.page.call(1, "Page.captureScreenshot", {"format": "png"})
        result = reply["result"]
        assert isinstance(result, dict)
        out.write_bytes(base64.b64decode(result["data"]))
        print(f"wrote {out}")
        return last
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
    p.add_argument("--wait", type=float, default=300.0, help="most real seconds before the capture")
    p.add_argument("--settle", type=float, default=8.0, help="seconds the timeline's end must stay put")
    p.add_argument("--timeline", default="sim", help="the timeline to wait on")
    p.add_argument("--trace", type=Path, help="CSV of each poll: wall_s, end_s, cursor_s")
    p.add_argument("--size", default="1600,1000", help="window size, W,H")
    p.add_argument("--gl", choices=sorted(GL_FLAGS), default="swiftshader", help="WebGL's software rasterizer")
    args = p.parse_args()
    if not args.source.startswith("http") and not Path(args.source).is_file():
        raise SystemExit(f"error: no recording at {args.source}")
    opts = {"timeline": args.timeline, "trace": args.trace, "gl": args.gl}
    shoot(args.source, args.out, args.wait, args.size, args.settle, **opts)


if __name__ == "__main__":
    main()
