"""A hostile peer against a whole local episode: what r0 pays for r1's forged publications.

Usage: python bench/bench_hostile.py [--attacks skip,future,window,replay] [--seed 11]
       [--scene-seed 4] [--t-max 120] [--rate 1400] [--json FILE]

Runs one 2-robot episode (``commcp up``: CommCP, oracle LLM and VLM, the seed and scene
seed given, sim mode) undisturbed, then once per attack with a flooder beside it
(``bench/flooder.py``: a process of its own with its own Zenoh session, a peer connected to
the run's endpoint, the one the sim host listens on, read from the sim's command line),
which publishes forged publications as r1 to r0 from r0's first publication until the
episode ends (see that file for each attack: ``skip``, ``future``, ``window``, ``replay``).

For each episode it prints one row: what the flooder published (count, rate, bytes each),
r0's peak resident memory (``VmHWM`` of ``/proc/PID/status``, sampled every 0.1 s) and its
growth over the undisturbed episode, r0's CPU seconds (utime + stime of ``/proc/PID/stat``,
its last sample), the publications r0 reports it dropped (its stop line, by kind), the sim
host's peak memory, the episode's SR and whether its result equals the undisturbed one
(everything but ``run`` and ``wall_time_s``). The machine may be shared: ``uptime`` is
printed before and after. Every child (``up`` and what it started, the flooders) is
stopped on every path, SIGTERM included.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from bench.hostile_procs import Drain, Sampler, Starter, Usage, argv_of, children_of, command_of, flag  # noqa: E402
from tests.conftest import Children  # noqa: E402

ATTACKS = ("skip", "future", "window", "replay")

DROPS = re.compile(r"\br0 dropped \S+ publications? of partners: (.*)$")


# --- one episode ----------------------------------------------------------------------------


@dataclass
class Episode:
    attack: str  # "" undisturbed
    result: dict[str, Any]
    r0: Usage
    sim: Usage
    wall_s: float
    drops: dict[str, int] = field(default_factory=dict)
    flood: dict[str, Any] = field(default_factory=dict)
    log: str = ""

    @property
    def sr(self) -> float:
        return float(self.result.get("success_rate", -1.0))


def comparable(result: dict[str, Any]) -> dict[str, Any]:
    """A result without what differs between two runs of one episode (its run id, wall time)."""
    return {k: v for k, v in result.items() if k not in ("run", "wall_time_s")}


def differences(result: dict[str, Any], calm: dict[str, Any]) -> list[str]:
    """Where ``result`` differs from ``calm`` (beyond :func:`comparable`): ``key`` or ``key[i].field``."""
    out = []
    mine, theirs = comparable(result), comparable(calm)
    for key in sorted(set(mine) | set(theirs)):
        a, b = mine.get(key), theirs.get(key)
        if a == b:
            continue
        if isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
            for i, (x, y) in enumerate(zip(a, b, strict=True)):
                if isinstance(x, dict) and isinstance(y, dict):
                    out += [f"{key}[{i}].{k}" for k in sorted(set(x) | set(y)) if x.get(k) != y.get(k)]
                elif x != y:
                    out.append(f"{key}[{i}]")
        else:
            out.append(key)
    return out


def value_at(result: dict[str, Any], where: str) -> Any:
    """The value at a :func:`differences` path."""
    key, _, rest = where.partition("[")
    if not rest:
        return result.get(key)
    index, _, name = rest.partition("].")
    return result[key][int(index)].get(name) if name else result[key][int(index.rstrip("]"))]


def drops_of(log: str) -> dict[str, int]:
    """r0's dropped publications by kind, from its stop line (none: no line)."""
    for line in log.splitlines():
        found = DROPS.search(line)
        if found:
            return {kind: int(n) for kind, _, n in (item.rpartition(" ") for item in found[1].split(", "))}
    return {}


def up_args(run: str, out: Path, seed: int, scene_seed: int, t_max: float) -> list[str]:
    return ["-m", "commcp_apps", "up", "--run", run, "--robots", "2", "--method", "commcp", "--seed", str(seed),
            f"--scene.seed={scene_seed}", f"--time.t_max={t_max:g}", "--models.llm.name=oracle",
            "--models.llm.backend=oracle", "--agent.log_decisions=false", f"--output.results={out}"]  # fmt: skip


def wait_processes(up: subprocess.Popen[bytes], timeout: float) -> tuple[int, int, str]:
    """The pids of ``up``'s sim host and r0, and the endpoint the sim listens on."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and up.poll() is None:
        found: dict[str, tuple[int, list[str]]] = {}
        for pid in children_of(up.pid):
            argv = argv_of(pid)
            command, robot = command_of(argv)
            if command == "sim" or (command == "agent" and robot == "r0"):
                found[command] = (pid, argv)
        if len(found) == 2:
            sim_pid, sim_argv = found["sim"]
            return sim_pid, found["agent"][0], flag(sim_argv, "--listen")
        time.sleep(0.05)
    raise RuntimeError(f"the run's sim host and r0 did not start within {timeout:.0f} s (up exit {up.poll()})")


def stop_child(proc: subprocess.Popen[bytes], timeout: float = 15.0) -> None:
    """SIGINT (the flooder writes its report), then SIGKILL."""
    if proc.poll() is None:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGINT)
        try:
            proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=timeout)


def run_episode(
    kids: Starter,
    directory: Path,
    attack: str = "",
    seed: int = 11,
    scene_seed: int = 4,
    t_max: float = 120.0,
    rate: float = 1400.0,
    timeout: float = 600.0,
    logs: Path | None = None,
) -> Episode:
    """One episode, with the flooder of ``attack`` beside it ("" undisturbed); its output
    and result go into ``logs/<run>.log`` and ``.json`` when ``logs`` is given."""
    run = f"hostile-{attack or 'calm'}"
    out, report = directory / f"{run}.json", directory / f"{run}-flood.json"
    started = time.monotonic()
    up = kids.start(*up_args(run, out, seed, scene_seed, t_max), env={"RERUN": "off"})
    up_out, up_err = Drain(up.stdout), Drain(up.stderr)
    sim_pid, r0_pid, endpoint = wait_processes(up, 120.0)
    sampler = Sampler({"r0": r0_pid, "sim": sim_pid})
    flooder = None
    if attack:
        flooder = kids.start(str(ROOT / "bench" / "flooder.py"), "--endpoint", endpoint, "--run", run,
                             "--attack", attack, "--rate", f"{rate:g}", "--out", str(report))  # fmt: skip
        flood_out, flood_err = Drain(flooder.stdout), Drain(flooder.stderr)
    code = wait_for(up, timeout)
    wall = time.monotonic() - started
    if flooder is not None:
        stop_child(flooder)
    usage = sampler.stop()
    log = up_out.text() + "\n" + up_err.text()
    if logs is not None:
        keep_logs(logs, run, log, out)
    if code != 0:
        raise RuntimeError(f"episode {run} ended with {code} after {wall:.0f} s:\n" + "\n".join(log.splitlines()[-30:]))
    flood = flood_report(attack, report, flood_out.text() + flood_err.text()) if flooder is not None else {}
    result = json.loads(out.read_text())
    return Episode(attack, result, usage["r0"], usage["sim"], wall, drops_of(log), flood, log)


def wait_for(proc: subprocess.Popen[bytes], timeout: float) -> int | None:
    """Its exit code, or None when it runs past ``timeout``."""
    try:
        return proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        return None


def keep_logs(logs: Path, run: str, log: str, out: Path) -> None:
    logs.mkdir(parents=True, exist_ok=True)
    (logs / f"{run}.log").write_text(log)
    if out.exists():
        (logs / f"{run}.json").write_text(out.read_text())


def flood_report(attack: str, report: Path, output: str) -> dict[str, Any]:
    """The flooder's own count of what it published (an error when it published nothing)."""
    if not report.exists():
        raise RuntimeError(f"the {attack} flooder wrote no report:\n{output}")
    flood: dict[str, Any] = json.loads(report.read_text())
    if not flood.get("published"):
        raise RuntimeError(f"the {attack} flooder published nothing: {flood}\n{output}")
    return flood


# --- the table ------------------------------------------------------------------------------

COLUMNS = (
    ("episode", 10), ("published", 9), ("rate/s", 7), ("B each", 7), ("r0 peak MB", 10), ("vs calm", 8),
    ("r0 CPU s", 8), ("sim peak MB", 11), ("SR", 5), ("same", 4), ("wall s", 6), ("r0 dropped", 0),
)  # fmt: skip


def row(cells: list[str]) -> str:
    return "  ".join(c.rjust(w) if w else c for c, (_, w) in zip(cells, COLUMNS, strict=True)).rstrip()


def cells(ep: Episode, calm: Episode) -> list[str]:
    flood = ep.flood
    drops = ", ".join(f"{k} {n}" for k, n in sorted(ep.drops.items())) or "-"
    return [
        ep.attack or "undisturbed",
        str(flood.get("published", "-")),
        f"{flood['rate_per_s']:.0f}" if flood else "-",
        str(flood.get("bytes_each", "-")),
        f"{ep.r0.peak_kb / 1024:.1f}",
        f"{(ep.r0.peak_kb - calm.r0.peak_kb) / 1024:+.1f}" if ep is not calm else "",
        f"{ep.r0.cpu_s:.1f}",
        f"{ep.sim.peak_kb / 1024:.1f}",
        f"{ep.sr:.2f}",
        ("yes" if comparable(ep.result) == comparable(calm.result) else "NO") if ep is not calm else "",
        f"{ep.wall_s:.0f}",
        drops,
    ]


def uptime() -> str:
    return subprocess.run(["uptime"], capture_output=True, text=True, check=False).stdout.strip()


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--attacks", default=",".join(ATTACKS), help="comma-separated, of " + ", ".join(ATTACKS))
    parser.add_argument("--seed", type=int, default=11)
    parser.add_argument("--scene-seed", type=int, default=4)
    parser.add_argument("--t-max", type=float, default=120.0, help="the episode's time budget (simulated s)")
    parser.add_argument("--rate", type=float, default=1400.0, help="the flooder's publications per second at most")
    parser.add_argument("--timeout", type=float, default=600.0, help="wall-clock limit of one episode (s)")
    parser.add_argument("--json", default="", help="also write every episode's figures to this file")
    parser.add_argument("--logs", default="", help="write each episode's output and result into this directory")
    args = parser.parse_args(argv)
    args.attacks = [a for a in args.attacks.split(",") if a]
    bad = [a for a in args.attacks if a not in ATTACKS]
    if bad:
        parser.error(f"unknown attacks {bad}; of {', '.join(ATTACKS)}")
    return args


def on_sigterm(_signum: int, _frame: object) -> None:
    raise SystemExit(143)  # unwinds through the ``finally`` that stops the children


@contextlib.contextmanager
def processes() -> Iterator[Children]:
    kids = Children()
    try:
        yield kids
    finally:
        kids.stop_all()


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    signal.signal(signal.SIGTERM, on_sigterm)
    print(f"before: {uptime()}", flush=True)
    episode = f"--seed {args.seed} --scene.seed={args.scene_seed} --time.t_max={args.t_max:g}"
    print(f"episode: commcp up --robots 2 --method commcp {episode}, oracle LLM and VLM; flood rate at most "
          f"{args.rate:g}/s", flush=True)  # fmt: skip
    episodes: list[Episode] = []
    with tempfile.TemporaryDirectory(prefix="hostile-") as tmp:
        for attack in ["", *args.attacks]:
            with processes() as kids:
                ep = run_episode(kids, Path(tmp), attack, args.seed, args.scene_seed, args.t_max, args.rate,
                                 args.timeout, Path(args.logs) if args.logs else None)  # fmt: skip
            episodes.append(ep)
            print(f"  {attack or 'undisturbed'}: done in {ep.wall_s:.0f} s", flush=True)
    calm = episodes[0]
    print(row([name for name, _ in COLUMNS]))
    for ep in episodes:
        print(row(cells(ep, calm)))
    for ep in episodes[1:]:
        differ = differences(ep.result, calm.result)
        if differ:
            shown = ", ".join(f"{d} {value_at(ep.result, d)} (undisturbed {value_at(calm.result, d)})" for d in differ)
            print(f"{ep.attack}: the result differs in {shown}")
    print(f"after: {uptime()}", flush=True)
    if args.json:
        figures = [{"attack": ep.attack, "flood": ep.flood, "r0_peak_kb": ep.r0.peak_kb, "r0_cpu_s": ep.r0.cpu_s,
                    "sim_peak_kb": ep.sim.peak_kb, "sr": ep.sr, "wall_s": ep.wall_s, "r0_drops": ep.drops,
                    "same": comparable(ep.result) == comparable(calm.result)} for ep in episodes]  # fmt: skip
        Path(args.json).write_text(json.dumps(figures, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
