"""How far a live Rerun web viewer lags behind the episode it shows, in sim seconds.

    python bench/bench_rerun_lag.py                       # 2-robot demo, pace 2.5 (the default) and unpaced
    python bench/bench_rerun_lag.py --robots 8 --pace 2.5 # 8 robots (commcp up, CommCP)
    python bench/bench_rerun_lag.py --pace 5 --shot docs/rerun-live.png   # the README's screenshot

Starts a Rerun server with its web viewer on loopback (``rerun --serve-web``), opens the
viewer in headless Chromium (software WebGL, as ``scripts/rerun_screenshot.py`` does; ``--gl``
``llvmpipe``, Mesa's, the default, or ``swiftshader``, Chromium's own) and
waits until the page's viewer is up; then runs the episode with ``--rerun connect`` to that
server (``commcp demo --oracle-llm`` for 2 robots, ``commcp up --robots N --method commcp
--models.llm.backend=oracle`` otherwise) and every half second compares:

* **sent**: the newest sim time any robot has stepped to (the agents' per-step lines,
  timestamped as they arrive; a robot's stop is not a step, see :class:`Sent`), and
* **shown**: the viewer's time cursor on the ``sim`` timeline (the default blueprint
  follows the newest data), read from the viewer's own state.

The lag is sent minus shown, from the first step until the run exits; "catch-up" is how
long after the run's exit the viewer shows the episode's last step. Needs ``chromium`` on
PATH. Each configuration runs once, one after the other, on the same machine: keep the
machine quiet, and read the load average it prints.
"""

from __future__ import annotations

import argparse
import base64
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "scripts"))

from rerun_screenshot import GL_FLAGS, DevTools, Viewer, start_browser, start_server  # noqa: E402

from commcp_apps.viz.serve import grpc_url, web_url  # noqa: E402

VERBOSE = bool(os.environ.get("BENCH_VERBOSE"))
STEP = re.compile(r" step \d+ t=([\d.]+) ")


@dataclass(frozen=True)
class Options:
    """What the command line sets for every run."""

    shot: Path | None = None  # --shot: a screenshot of the viewer once it shows the end
    extra: tuple[str, ...] = ()  # --set KEY=VALUE: more overrides for the run
    size: str = "1600,1000"  # --size: chromium's window (software WebGL draws every pixel on the CPU)
    idle_s: float = 3.0  # --idle: seconds the loaded viewer is left alone before the run starts
    gl: str = "llvmpipe"  # --gl: WebGL's software rasterizer (rerun_screenshot.GL_FLAGS)


@dataclass
class Sent:
    """The newest sim time the run has stepped to, by wall time (fed from its output): the
    agents' step lines, each an observation a robot logs. A robot's "stopped at T" line is
    not one: T includes its last step's messages (the time model charges them), the sim
    releases a stop without pacing, and nothing is logged at T, so no viewer can show it
    until other robots get there (counted as sent, those stops were the 8-robot runs'
    largest lags: r0 stopped at 40.2 s while the others stepped at 21 s)."""

    times: list[tuple[float, float]] = field(default_factory=list)
    lines: list[str] = field(default_factory=list)

    def feed(self, stream: object) -> None:
        for line in stream:  # type: ignore[attr-defined]
            self.lines.append(line)
            match = STEP.search(line)
            if match:
                self.times.append((time.time(), float(match.group(1))))
                if VERBOSE:
                    print(f"    {time.time():.1f} run: {line.strip()[:110]}", flush=True)

    def at(self, wall: float) -> float | None:
        seen = [t for w, t in self.times if w <= wall]
        return max(seen) if seen else None


def run_command(robots: int, pace: float, t_max: float, url: str, extra: tuple[str, ...] = ()) -> list[str]:
    common = [f"--time.t_max={t_max}", "--agent.log_decisions=true", f"--rerun.pace={pace}", "-v", *extra]
    common += ["--rerun", "connect", url]
    if robots == 2:
        return [sys.executable, "-m", "commcp_apps", "demo", "--oracle-llm", *common]
    oracle = ["--models.llm.name=oracle", "--models.llm.backend=oracle"]
    return [sys.executable, "-m", "commcp_apps", "up", "--robots", str(robots), "--method", "commcp", *oracle, *common]


@dataclass
class Outcome:
    robots: int
    pace: float
    episode_s: float
    sim_end: float
    lags: list[tuple[float, float, bool]]  # (wall s since the run started, sent - shown, anything shown)
    size: str
    catch_up_s: float | None
    load: str


def wait_for_page(viewer: Viewer, timeout_s: float = 120.0) -> float:
    start = time.monotonic()
    while time.monotonic() - start < timeout_s:
        reply = viewer.page.call(7, "Runtime.evaluate", {"expression": "!!window._handle", "returnByValue": True})
        result = reply.get("result")
        if isinstance(result, dict) and result.get("result", {}).get("value") is True:
            return time.monotonic() - start
        time.sleep(0.5)
    raise SystemExit("the web viewer never came up in chromium")


def cursor_s(viewer: Viewer) -> float | None:
    shown = viewer.state()
    value = shown.cursor if shown.cursor is not None else shown.end
    return value / 1e9 if value is not None else None


def measure(robots: int, pace: float, t_max: float, settle_s: float, opts: Options) -> Outcome:
    server, grpc, web = start_server()
    proxy = grpc_url(grpc)
    profile = tempfile.mkdtemp()
    procs: list[Any] = [server]
    try:
        browser, devtools = start_browser(profile, opts.size, web_url(web, proxy), opts.gl)
        procs.append(browser)
        viewer = Viewer(DevTools(devtools), "sim", None)
        up_s = wait_for_page(viewer)
        print(f"  viewer up after {up_s:.0f} s (WebGL: {viewer.webgl_renderer()}); starting the run", flush=True)
        time.sleep(opts.idle_s)
        return _episode(viewer, (robots, pace, t_max, settle_s), proxy, procs, opts)
    finally:
        for proc in reversed(procs):
            proc.terminate()
            try:
                proc.wait(10)
            except subprocess.TimeoutExpired:
                proc.kill()
        shutil.rmtree(profile, ignore_errors=True)


def _episode(
    viewer: Viewer, plan: tuple[int, float, float, float], proxy: str, procs: list[Any], opts: Options
) -> Outcome:
    robots, pace, t_max, settle_s = plan
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    run = subprocess.Popen(run_command(robots, pace, t_max, proxy, opts.extra), cwd=ROOT, env=env, text=True,
                           stdout=subprocess.PIPE, stderr=subprocess.STDOUT)  # fmt: skip
    procs.append(run)
    sent = Sent()
    reader = threading.Thread(target=sent.feed, args=(run.stdout,), daemon=True)
    reader.start()
    start, lags = time.time(), []
    while run.poll() is None:
        time.sleep(0.5)
        now, shown = time.time(), cursor_s(viewer)
        newest = sent.at(now)
        if newest is not None:
            lags.append((now - start, newest - (shown or 0.0), shown is not None))
            if VERBOSE:
                print(f"    {now - start:5.1f} s: sent {newest:6.1f}, shown {shown}", flush=True)
    ended = time.time()
    reader.join(5)
    if run.returncode != 0:
        print("".join(sent.lines[-20:]))
        raise SystemExit(f"the run exited with code {run.returncode}")
    sim_end = max((t for _, t in sent.times), default=0.0)
    catch_up = None
    while time.time() - ended < settle_s:
        shown = cursor_s(viewer)
        if shown is not None and shown >= sim_end - 1e-6:
            catch_up = time.time() - ended
            break
        time.sleep(0.5)
    load = " ".join(f"{x:.1f}" for x in os.getloadavg())
    if opts.shot is not None:
        shoot(viewer, opts.shot, sim_end)
    return Outcome(robots, pace, ended - start, sim_end, lags, f"{opts.size} {opts.gl}", catch_up, load)


def shoot(viewer: Viewer, out: Path, sim_end: float) -> None:
    time.sleep(2.0)  # the frame of the last state painted
    reply = viewer.page.call(1, "Page.captureScreenshot", {"format": "png"})
    result = reply["result"]
    assert isinstance(result, dict)
    out.write_bytes(base64.b64decode(result["data"]))
    print(f"  wrote {out} (the viewer at {cursor_s(viewer) or 0:.1f} s of {sim_end:.1f} s)", flush=True)


def row(o: Outcome) -> str:
    """Lag over the whole run, and once the viewer first caught up (within 5 sim s: its own
    start-up, the WebAssembly viewer's first frames, is behind it)."""
    whole = sorted(lag for _, lag, _ in o.lags) or [float("nan")]
    caught = next((w for w, lag, drawn in o.lags if drawn and lag <= 5.0), float("inf"))
    live = [(w, lag) for w, lag, _ in o.lags if w >= caught]
    after = sorted(lag for _, lag in live) or [float("nan")]
    since = f"{live[0][0]:.0f}" if live else "never"
    catch = f"{o.catch_up_s:.1f}" if o.catch_up_s is not None else "not in time"
    pace = f"{o.pace:g}" if o.pace > 0 else "unpaced"
    head = f"| {o.robots} | {pace} | {o.size} | {o.episode_s:.0f} | {o.sim_end:.0f} | {max(whole):.1f} | {since} "
    return f"{head}| {statistics.median(after):.1f} | {_p95(after):.1f} | {max(after):.1f} | {catch} | {o.load} |"


def _p95(values: list[float]) -> float:
    return values[min(len(values) - 1, int(0.95 * len(values)))]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--robots", type=int, default=2)
    p.add_argument("--pace", type=float, nargs="+", default=[2.5, 0.0], help="sim s per wall s; 0 = unpaced")
    p.add_argument("--t-max", type=float, default=250.0)
    p.add_argument("--idle", type=float, default=Options.idle_s, help="seconds the loaded viewer idles before the run")
    p.add_argument("--settle", type=float, default=120.0, help="most seconds to wait for the viewer after the run")
    p.add_argument("--size", default=Options.size, help="chromium's window, W,H (the screenshots' 1600,1000)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="an override for the run")
    p.add_argument("--shot", type=Path, help="write a PNG of the viewer at the end of the last run")
    p.add_argument("--gl", choices=sorted(GL_FLAGS), default=Options.gl, help="WebGL's software rasterizer")
    args = p.parse_args()
    opts = Options(args.shot, tuple(f"--{kv}" for kv in args.set), args.size, args.idle, args.gl)
    if shutil.which("chromium") is None:
        raise SystemExit("error: chromium is not on PATH (apt-get install chromium)")
    outcomes = []
    for pace in args.pace:
        print(f"{args.robots} robots, pace {pace:g}:", flush=True)
        outcomes.append(measure(args.robots, pace, args.t_max, args.settle, opts))
    print("\n| robots | pace | window | run wall s | sim end | lag max | live after s | live lag p50 | p95 | max "
          "| catch-up s | load 1/5/15 |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for o in outcomes:
        print(row(o))


if __name__ == "__main__":
    main()
