"""CPU per robot step by process and by stage as the team grows, and the render comparison.

Usage: python bench/bench_step_cost.py [--robots 2,8,16,32] [--t-max 120] [--method commcp]
                                       [--no-render] [--json out.json]

Each team size runs one ``commcp up`` episode (oracle backends, sim mode, one worker replica
per model) on the same large procedural house (``--scene.size=large``, scene seed 0). A
thread samples every process of the run (psutil, every 0.1 s: user + system CPU seconds by
pid) and reads the launcher's output as it comes: the moment the sim has seen every robot
join ends the start-up stage. Per team size it prints:

- **start-up**: CPU seconds each process kind spent before the episode began (imports,
  scene generation, sessions, the GL context), summed over the processes of that kind;
- **episode**: CPU ms per robot step of each kind after that (sim, the agents together,
  the workers together, the launcher), their sum, and its ratio to the smallest team;
- steps, wall seconds, and the CPU the sampler could not attribute (a process's last
  0.1 s, from ``getrusage`` of the children; small);
- the prompts the workers served (choice and generation, from each worker's closing line) per
  robot step, and the agents' and workers' episode CPU per prompt: the method's work per
  step grows with the team (each fresh object against every partner's requests, every
  partner's open questions), so the ratio of the totals measures that work as much as the
  runtime's overhead, which the cost per prompt shows apart.

Then it runs ``bench/bench_render.py`` (raycast against raster, 320 x 240) so both figures
come from one run on one load. Keep the machine quiet: the figures measure all its load.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import resource
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import psutil

ROOT = Path(__file__).resolve().parent.parent
KINDS = ("sim", "agent", "worker", "launcher")
SERVED = re.compile(r"served (\d+) choice and (\d+) generation prompts")


def kind_of(argv: list[str]) -> str:
    """The process kind of a command line of the run (``other`` for helpers such as a viewer)."""
    for kind in ("sim", "agent", "worker"):
        if kind in argv[1:4]:
            return kind
    return "launcher" if "up" in argv[1:4] else "other"


class CpuSampler:
    """Last-seen CPU seconds by pid of a process tree (the root included), on a thread."""

    def __init__(self, root: int, every_s: float = 0.1) -> None:
        self.root, self.every_s = psutil.Process(root), every_s
        self.last: dict[int, tuple[str, float]] = {}
        self.marked: dict[int, tuple[str, float]] | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def __enter__(self) -> CpuSampler:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=5)

    def sample(self) -> None:
        try:
            procs = [self.root, *self.root.children(recursive=True)]
        except psutil.Error:
            return
        for p in procs:
            try:
                times = p.cpu_times()
                kind = kind_of(p.cmdline())  # read each time: a child forked but not yet exec'd shows its parent's
            except psutil.Error:
                continue
            self.last[p.pid] = (kind, times.user + times.system)

    def mark(self) -> None:
        """Take a sample now and keep it as the end of the start-up stage."""
        self.sample()
        self.marked = dict(self.last)

    def _run(self) -> None:
        while not self._stop.wait(self.every_s):
            self.sample()


def by_kind(samples: dict[int, tuple[str, float]], kinds: dict[int, str]) -> dict[str, float]:
    """CPU seconds by process kind, each pid counted as the kind ``kinds`` gives it (its
    last seen): a child sampled after its fork but before its exec showed the launcher's
    command line, and its CPU until then must not move from the launcher to its own kind."""
    out = dict.fromkeys(KINDS, 0.0)
    for pid, (kind, cpu) in samples.items():
        kind = kinds.get(pid, kind)
        if kind in out:
            out[kind] += cpu
    return out


@dataclass
class Row:
    robots: int
    steps: int
    wall_s: float
    startup_s: dict[str, float] = field(default_factory=dict)
    episode_ms_per_step: dict[str, float] = field(default_factory=dict)
    unattributed_s: float = 0.0
    prompts: int = 0

    @property
    def total_ms(self) -> float:
        return sum(self.episode_ms_per_step.values())

    @property
    def us_per_prompt(self) -> float:
        """The agents' and workers' episode CPU per prompt served (µs)."""
        e = self.episode_ms_per_step
        return 1e3 * (e["agent"] + e["worker"]) * self.steps / max(self.prompts, 1)


def watch_joins(proc: subprocess.Popen[str], robots: int, sampler: CpuSampler, lines: list[str]) -> None:
    """Keep the launcher's output; mark the sampler when the sim has seen every robot join."""
    joined = 0
    assert proc.stdout is not None
    for line in proc.stdout:
        lines.append(line)
        if "sim: robot " in line and line.rstrip().endswith(" joined"):
            joined += 1
            if joined == robots:
                sampler.mark()


def run_one(robots: int, t_max: float, method: str) -> Row:
    out = Path(tempfile.mkdtemp(prefix="commcp-step-cost-")) / "result.json"
    argv = [sys.executable, "-m", "commcp_apps", "up", "--robots", str(robots), "--method", method]
    argv += ["--scene.size=large", "--scene.seed=0", f"--time.t_max={t_max}", f"--output.results={out}"]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.monotonic()
    proc = subprocess.Popen(argv, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env={**os.environ, "RERUN": "off"})  # fmt: skip
    lines: list[str] = []
    with CpuSampler(proc.pid) as sampler:
        reader = threading.Thread(target=watch_joins, args=(proc, robots, sampler, lines), daemon=True)
        reader.start()
        proc.wait(timeout=3600)
        reader.join(timeout=10)
    wall = time.monotonic() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0 or sampler.marked is None:
        raise SystemExit(f"{robots} robots: commcp up failed ({proc.returncode}):\n{''.join(lines)[-3000:]}")
    steps = sum(int(r["steps"]) for r in json.loads(out.read_text())["robots"])
    kinds = {pid: kind for pid, (kind, _) in sampler.last.items()}
    startup, final = by_kind(sampler.marked, kinds), by_kind(sampler.last, kinds)
    total = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return Row(
        robots=robots,
        steps=steps,
        wall_s=round(wall, 1),
        startup_s={k: round(v, 2) for k, v in startup.items()},
        episode_ms_per_step={k: round(1e3 * (final[k] - startup[k]) / max(steps, 1), 2) for k in KINDS},
        unattributed_s=round(total - sum(final.values()), 2),
        prompts=served(lines),
    )


def served(lines: list[str]) -> int:
    """The prompts every worker of the run served, from their closing lines."""
    return sum(int(m[1]) + int(m[2]) for m in (SERVED.search(line) for line in lines) if m)


def table(rows: list[Row]) -> str:
    base = rows[0].total_ms
    head = ("| N | steps | wall s | start-up CPU s: sim / agents / workers / launcher "
            "| episode CPU ms per robot step: sim / agents / workers / launcher | total | ratio to N = "
            f"{rows[0].robots} | unattributed CPU s | prompts per step | agents + workers µs per prompt |")  # fmt: skip
    out = [head, "|---:|---:|---:|---|---|---:|---:|---:|---:|---:|"]
    for r in rows:
        s, e = r.startup_s, r.episode_ms_per_step
        out.append(
            f"| {r.robots} | {r.steps} | {r.wall_s} | {' / '.join(f'{s[k]:.1f}' for k in KINDS)} "
            f"| {' / '.join(f'{e[k]:.1f}' for k in KINDS)} | {r.total_ms:.1f} | {r.total_ms / base:.2f} "
            f"| {r.unattributed_s:.1f} | {r.prompts / max(r.steps, 1):.1f} | {r.us_per_prompt:.0f} |"
        )
    return "\n".join(out)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--robots", default="2,8,16,32")
    ap.add_argument("--t-max", type=float, default=120.0)
    ap.add_argument("--method", default="commcp")
    ap.add_argument("--no-render", action="store_true", help="skip the render comparison")
    ap.add_argument("--json", default="", help="also write the rows here")
    args = ap.parse_args()
    print(f"[step-cost] load {os.getloadavg()[0]:.2f} (1 min), {os.cpu_count()} cores", flush=True)
    rows = []
    for n in (int(x) for x in args.robots.split(",")):
        print(f"[step-cost] {n} robots ...", flush=True)
        rows.append(run_one(n, args.t_max, args.method))
    print(table(rows), flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps([asdict(r) for r in rows], indent=2))
    if not args.no_render:
        print("[step-cost] the render comparison (bench/bench_render.py --frames 30 --levels 4):", flush=True)
        subprocess.run([sys.executable, str(ROOT / "bench" / "bench_render.py"), "--frames", "30", "--levels", "4"],
                       cwd=ROOT, check=True)  # fmt: skip
    print(f"[step-cost] load after: {' '.join(f'{x:.2f}' for x in os.getloadavg())} (1, 5, 15 min)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
