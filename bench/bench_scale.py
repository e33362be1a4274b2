"""How a run's cost grows with the team: N = 2, 4, 8, 16, 32 robots on one large house.

Usage: python bench/bench_scale.py [--robots 2,4,8,16,32] [--t-max 60] [--method commcp]
                                   [--out docs/results/scaling]

Each team size runs one ``commcp up`` episode (oracle backends, sim mode, one worker
replica per model) on the same large procedural house (``--scene.size=large``), asking it
for ``3 N`` questions. Per run it reports:

- wall time per simulated second (the episode's wall clock / T_max);
- CPU per robot step: the CPU seconds of every process of the run (the launcher's
  children, from ``getrusage``) over the robots' steps;
- cost per robot per simulated second: CPU seconds / (N x T_max), the figure that stays
  flat when cost is linear in the team;
- peak RSS per process kind (sim, agent: mean over agents, worker), sampled every 0.5 s;
- agent-to-agent bus latency (a partner's publish to the receiving agent's event loop)
  and the VLM worker's queue time: the median of the agents' p50s and the largest p99
  (each agent logs its own at the end of the run).

It writes ``scaling.json`` and ``scaling.png`` into ``--out`` and prints a table, the load
average and a least-squares slope of CPU per simulated second against N. On a shared
machine the figures measure the other load too: keep it quiet, and read the load line.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import resource
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import psutil

ROOT = Path(__file__).resolve().parent.parent
FIGURES = re.compile(
    r"(?P<rid>r\d+) figures: bus latency n \d+, p50 (?P<bus50>[\d.na]+) ms, p99 (?P<bus99>[\d.na]+) ms;"
    r".*vlm queue n \d+, p50 (?P<q50>[\d.na]+) ms, p99 (?P<q99>[\d.na]+) ms"
)


@dataclass
class Row:
    robots: int
    t_max_s: float
    wall_s: float
    cpu_s: float
    steps: int
    wall_per_sim_s: float
    cpu_ms_per_robot_step: float
    cpu_ms_per_robot_sim_s: float
    rss_sim_mb: float
    rss_agent_mb: float
    rss_worker_mb: float
    bus_p50_ms: float
    bus_p99_ms: float
    queue_p50_ms: float
    queue_p99_ms: float
    sr: float


class RssSampler:
    """Peak RSS per process of a process tree, sampled on a thread."""

    def __init__(self, root: int, every_s: float = 0.5) -> None:
        self.root, self.every_s = psutil.Process(root), every_s
        self.peak: dict[int, tuple[str, float]] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def __enter__(self) -> RssSampler:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=5)

    def _run(self) -> None:
        while not self._stop.wait(self.every_s):
            try:
                procs = self.root.children(recursive=True)
            except psutil.Error:
                return
            for p in procs:
                try:
                    mb = p.memory_info().rss / 2**20
                    kind = _kind(p.cmdline())
                except psutil.Error:
                    continue
                self.peak[p.pid] = (kind, max(mb, self.peak.get(p.pid, ("", 0.0))[1]))

    def mean_peak(self, kind: str) -> float:
        values = [mb for k, mb in self.peak.values() if k == kind]
        return statistics.fmean(values) if values else float("nan")


def _kind(argv: list[str]) -> str:
    for kind in ("sim", "agent", "worker"):
        if kind in argv:
            return kind
    return "other"


def _median(values: list[float]) -> float:
    return statistics.median(values) if values else float("nan")


def run_one(robots: int, t_max: float, method: str, seed: int) -> Row:
    out = Path(tempfile.mkdtemp(prefix="commcp-scale-")) / "result.json"
    argv = [sys.executable, "-m", "commcp_apps", "up", "--robots", str(robots), "--method", method]
    argv += ["--scene.size=large", f"--scene.seed={seed}", f"--time.t_max={t_max}", f"--output.results={out}"]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.monotonic()
    proc = subprocess.Popen(argv, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env={**os.environ, "RERUN": "off"})  # fmt: skip
    with RssSampler(proc.pid) as rss:
        text, _ = proc.communicate(timeout=3600)
    wall = time.monotonic() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        raise SystemExit(f"{robots} robots: commcp up failed ({proc.returncode}):\n{text[-3000:]}")
    result = json.loads(out.read_text())
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    steps = sum(int(r["steps"]) for r in result["robots"])
    figures = [m.groupdict() for m in FIGURES.finditer(text)]
    num = [{k: float(v) for k, v in f.items() if k != "rid"} for f in figures]
    return Row(
        robots=robots,
        t_max_s=t_max,
        wall_s=round(wall, 2),
        cpu_s=round(cpu, 2),
        steps=steps,
        wall_per_sim_s=round(wall / t_max, 4),
        cpu_ms_per_robot_step=round(1e3 * cpu / max(steps, 1), 2),
        cpu_ms_per_robot_sim_s=round(1e3 * cpu / (robots * t_max), 2),
        rss_sim_mb=round(rss.mean_peak("sim"), 1),
        rss_agent_mb=round(rss.mean_peak("agent"), 1),
        rss_worker_mb=round(rss.mean_peak("worker"), 1),
        bus_p50_ms=round(_median([f["bus50"] for f in num]), 2),
        bus_p99_ms=round(max((f["bus99"] for f in num), default=float("nan")), 2),
        queue_p50_ms=round(_median([f["q50"] for f in num]), 2),
        queue_p99_ms=round(max((f["q99"] for f in num), default=float("nan")), 2),
        sr=float(result["success_rate"]),
    )


def slope(rows: list[Row]) -> float:
    """Least-squares slope of CPU ms per simulated second against N (ms per added robot)."""
    xs = [r.robots for r in rows]
    ys = [1e3 * r.cpu_s / r.t_max_s for r in rows]
    mx, my = statistics.fmean(xs), statistics.fmean(ys)
    den = sum((x - mx) ** 2 for x in xs)
    return sum((x - mx) * (y - my) for x, y in zip(xs, ys, strict=True)) / den if den else float("nan")


def table(rows: list[Row]) -> str:
    head = ("| N | wall / sim-s | CPU ms / robot step | CPU ms / robot / sim-s | RSS MB sim / agent / worker "
            "| bus p50 / p99 ms | VLM queue p50 / p99 ms | SR |")  # fmt: skip
    lines = [head, "|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        lines.append(
            f"| {r.robots} | {r.wall_per_sim_s:.3f} | {r.cpu_ms_per_robot_step:.1f} | {r.cpu_ms_per_robot_sim_s:.1f} "
            f"| {r.rss_sim_mb:.0f} / {r.rss_agent_mb:.0f} / {r.rss_worker_mb:.0f} | {r.bus_p50_ms:.2f} / "
            f"{r.bus_p99_ms:.2f} | {r.queue_p50_ms:.2f} / {r.queue_p99_ms:.2f} | {r.sr:.2f} |"
        )
    return "\n".join(lines)


def plot(rows: list[Row], path: Path, note: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    xs = [r.robots for r in rows]
    fig, (left, right) = plt.subplots(1, 2, figsize=(10.5, 4.0))
    left.plot(xs, [r.cpu_ms_per_robot_sim_s for r in rows], "o-", color="#0072B2", label="CPU per robot per sim-s")
    left.plot(xs, [r.cpu_ms_per_robot_step for r in rows], "s--", color="#D55E00", label="CPU per robot step")
    left.set_ylabel("CPU ms")
    right.plot(xs, [r.wall_per_sim_s for r in rows], "o-", color="#009E73", label="wall s per sim-s")
    right.set_ylabel("wall seconds per simulated second")
    for ax in (left, right):
        ax.set_xscale("log", base=2)
        ax.set_xticks(xs, [str(x) for x in xs])
        ax.set_xlabel("robots (one agent process each)")
        ax.set_ylim(bottom=0)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="upper left")
    fig.suptitle(f"Cost of a CommCP run by team size — backend: oracle (stand-in); {note}", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--robots", default="2,4,8,16,32")
    ap.add_argument("--t-max", type=float, default=60.0)
    ap.add_argument("--method", default="commcp")
    ap.add_argument("--seed", type=int, default=0, help="the large house's scene seed")
    ap.add_argument("--out", default="docs/results/scaling")
    args = ap.parse_args()
    teams = [int(x) for x in args.robots.split(",") if x]
    load_before = os.getloadavg()
    rows = []
    for n in teams:
        print(f"[scale] {n} robots ...", flush=True)
        rows.append(run_one(n, args.t_max, args.method, args.seed))
        print(table(rows[-1:]).splitlines()[-1], flush=True)
    load_after = os.getloadavg()
    note = f"{os.cpu_count()} cores, load {load_before[0]:.1f} -> {load_after[0]:.1f}"
    out = ROOT / args.out
    out.mkdir(parents=True, exist_ok=True)
    (out / "scaling.json").write_text(json.dumps({"note": note, "rows": [asdict(r) for r in rows]}, indent=1) + "\n")
    plot(rows, out / "scaling.png", note)
    print(table(rows))
    print(f"slope: {slope(rows):.1f} CPU ms per simulated second per added robot; {note}")
    print(f"written {out / 'scaling.json'} and {out / 'scaling.png'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
