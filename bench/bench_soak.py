"""Soak check: one long-lived inference worker serving many episodes in turn must not grow.

Usage: python bench/bench_soak.py [--episodes 20] [--backend oracle|transformers] [--model M] [--t-max S]

Starts ONE worker process (``python -m commcp_apps worker``: the default ``models.llm``, the
oracle), listening on a unix socket in a fresh temporary directory (the worker binds its
own address, no port is handed over), then runs ``--episodes`` episodes one after the
other against it with ``python -m commcp_apps up --worker-connect <endpoint>``: small
procedural scenes (``--scene.seed=i``), 2 robots, CommCP, oracle VLM and LLM, run ids
``soak-1``, ``soak-2``, ... After each episode (and once the worker's descriptor count has
settled) it samples the worker's resident memory (``VmRSS``, and the shared-memory part
``RssShmem``, from ``/proc/PID/status``) and its open descriptors (``/proc/PID/fd``), and
prints one row per episode with the growth against the sample after episode 1.

``--backend transformers`` (model ``smollm2`` by default) serves the LLM role with the
real SmolLM2: then a second long-lived worker serves the oracle VLM role (it connects to
the first, so ``--worker-connect`` reaches both), and both are sampled.

The last line reads ``soak: episodes=N rss_growth_pct=X fds_growth_pct=Y PASS`` (or
``FAIL``), the largest growth over the sampled workers; the exit status is 1 when a growth
reaches ``--max-growth-pct`` (default 10), 2 when an episode or a worker fails. Every child
(workers, ``up`` and what it started) is stopped on every path, SIGTERM included.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO, NoReturn

ROOT = Path(__file__).resolve().parent.parent
PAGE_KB = 1024.0


@dataclass
class Worker:
    """One long-lived worker child and its log."""

    model: str
    endpoint: str
    proc: subprocess.Popen[bytes]
    log: IO[bytes]

    def tail(self, lines: int = 20) -> str:
        self.log.flush()
        return "\n".join(Path(self.log.name).read_text(errors="replace").splitlines()[-lines:])


@dataclass(frozen=True)
class Usage:
    """What one process holds: resident memory (of it shared memory) and open descriptors."""

    rss_kb: int
    shmem_kb: int
    fds: int


def usage(pid: int) -> Usage:
    """The process' VmRSS, RssShmem (kB) and open descriptor count, from /proc."""
    fields: dict[str, int] = {}
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        name, _, value = line.partition(":")
        if name in ("VmRSS", "RssShmem"):
            fields[name] = int(value.split()[0])
    return Usage(fields.get("VmRSS", 0), fields.get("RssShmem", 0), len(os.listdir(f"/proc/{pid}/fd")))


def settled_usage(pid: int, settle_s: float) -> Usage:
    """``usage`` once the descriptor count has stopped changing (peers' sockets closing), or
    after ``settle_s``."""
    deadline = time.monotonic() + settle_s
    last = usage(pid)
    while time.monotonic() < deadline:
        time.sleep(0.5)
        now = usage(pid)
        if now.fds == last.fds:
            return now
        last = now
    return last


def growth_pct(first: float, now: float) -> float:
    return 100.0 * (now - first) / first if first else 0.0


# --- children -----------------------------------------------------------------------------


def stop(proc: subprocess.Popen[bytes]) -> None:
    """SIGTERM, then SIGKILL; the child's own process group when it has one."""
    for sig in (signal.SIGTERM, signal.SIGKILL):
        if proc.poll() is not None:
            return
        with contextlib.suppress(ProcessLookupError):
            if os.getpgid(proc.pid) == proc.pid:
                os.killpg(proc.pid, sig)
            else:
                proc.send_signal(sig)
        with contextlib.suppress(subprocess.TimeoutExpired):
            proc.wait(timeout=10)


def worker_argv(model: str, backend: str, endpoint: str, connect: str | None) -> list[str]:
    argv = [sys.executable, "-m", "commcp_apps", "worker", f"--models.llm.name={model}",
            f"--models.llm.backend={backend}", "--replica", f"soak-{model}", "--listen", endpoint,
            "--log-level", "WARNING"]  # fmt: skip
    return argv + (["--connect", connect] if connect else [])


@contextlib.contextmanager
def worker_process(model: str, backend: str, directory: Path, connect: str | None = None) -> Iterator[Worker]:
    """One worker on ``unixsock-stream/<directory>/<model>.sock``, stopped on exit."""
    endpoint = f"unixsock-stream/{directory / (model + '.sock')}"
    with open(directory / f"worker-{model}.log", "wb") as log:
        argv = worker_argv(model, backend, endpoint, connect)
        print(f"start: {' '.join(argv[1:])}", flush=True)
        # Same process group as this script: a kill of the group stops the worker too.
        proc = subprocess.Popen(argv, cwd=ROOT, stdout=log, stderr=subprocess.STDOUT,
                                env={**os.environ, "PYTHONUNBUFFERED": "1"})  # fmt: skip
        try:
            yield Worker(model, endpoint, proc, log)
        finally:
            stop(proc)


def wait_listening(worker: Worker, timeout: float) -> None:
    """Wait until the worker's socket exists (it binds after loading its model)."""
    path = Path(worker.endpoint.partition("/")[2])
    deadline = time.monotonic() + timeout
    while not path.exists():
        if worker.proc.poll() is not None:
            fail(f"worker {worker.model} exited ({worker.proc.returncode}):\n{worker.tail()}")
        if time.monotonic() > deadline:
            fail(f"worker {worker.model} not listening after {timeout:.0f} s:\n{worker.tail()}")
        time.sleep(0.2)


def fail(message: str) -> NoReturn:
    print(f"soak: error: {message}", file=sys.stderr, flush=True)
    raise SystemExit(2)


# --- episodes -----------------------------------------------------------------------------


def up_argv(args: argparse.Namespace, endpoint: str, episode: int) -> list[str]:
    argv = [sys.executable, "-m", "commcp_apps", "up", "--worker-connect", endpoint, "--run", f"soak-{episode}",
            "--robots", "2", "--method", "commcp", "--log-level", "WARNING",
            "--scene.source=procedural", "--scene.size=small", f"--scene.seed={episode}",
            f"--models.llm.name={args.model}", f"--models.llm.backend={args.backend}",
            "--models.vlm.name=oracle", "--models.vlm.backend=oracle",
            "--agent.log_decisions=false", "--rerun.mode=off"]  # fmt: skip
    if args.backend != "oracle":
        argv.append("--agent.skip_analysis=true")  # one-stage relevance, as the demo: minutes on a CPU
    return argv + ([f"--time.t_max={args.t_max:g}"] if args.t_max > 0 else [])


def run_episode(args: argparse.Namespace, endpoint: str, episode: int, directory: Path) -> float:
    """One ``commcp up`` against the running workers; its wall time, or exit 2 on failure."""
    start = time.monotonic()
    log_path = directory / f"episode-{episode}.log"
    with open(log_path, "wb") as log:
        proc = subprocess.Popen(up_argv(args, endpoint, episode), cwd=ROOT, stdout=log, stderr=subprocess.STDOUT,
                                env={**os.environ, "PYTHONUNBUFFERED": "1"})  # fmt: skip
        try:
            code = proc.wait(timeout=args.episode_timeout)
        except subprocess.TimeoutExpired:
            code = -1
        finally:
            stop(proc)
    if code != 0:
        tail = "\n".join(log_path.read_text(errors="replace").splitlines()[-25:])
        fail(f"episode {episode} ended with {code} (log {log_path}):\n{tail}")
    return time.monotonic() - start


def check_alive(workers: list[Worker]) -> None:
    for w in workers:
        if w.proc.poll() is not None:
            fail(f"worker {w.model} exited ({w.proc.returncode}):\n{w.tail()}")


# --- the soak -----------------------------------------------------------------------------


def print_row(cells: list[str]) -> None:
    widths = (7, 7, 10, 8, 9, 5, 10, 10)
    print("  ".join(c.rjust(w) for c, w in zip(cells, widths, strict=True)), flush=True)


def soak(args: argparse.Namespace, workers: list[Worker], directory: Path) -> tuple[float, float]:
    """Run the episodes; (largest RSS growth %, largest fd growth %) after episode 1."""
    before = {w.model: usage(w.proc.pid) for w in workers}
    for w in workers:
        u = before[w.model]
        print(f"worker {w.model} (pid {w.proc.pid}) before episode 1: RSS {u.rss_kb / PAGE_KB:.1f} MB, "
              f"shmem {u.shmem_kb / PAGE_KB:.1f} MB, {u.fds} fds", flush=True)  # fmt: skip
    print_row(["episode", "wall s", "worker", "RSS MB", "shmem MB", "fds", "RSS +%", "fds +%"])
    first: dict[str, Usage] = {}
    worst = (0.0, 0.0)
    for episode in range(1, args.episodes + 1):
        wall = run_episode(args, workers[0].endpoint, episode, directory)
        check_alive(workers)
        for w in workers:
            u = settled_usage(w.proc.pid, args.settle_s)
            base = first.setdefault(w.model, u)
            rss, fds = growth_pct(base.rss_kb, u.rss_kb), growth_pct(base.fds, u.fds)
            worst = (max(worst[0], rss), max(worst[1], fds))
            print_row([str(episode), f"{wall:.1f}", w.model, f"{u.rss_kb / PAGE_KB:.1f}",
                       f"{u.shmem_kb / PAGE_KB:.1f}", str(u.fds), f"{rss:+.1f}", f"{fds:+.1f}"])  # fmt: skip
    for w in workers:
        last = usage(w.proc.pid)
        print(f"worker {w.model}: RSS after episode {args.episodes} / after episode 1 = "
              f"{last.rss_kb / first[w.model].rss_kb:.3f}, fds {last.fds / first[w.model].fds:.3f}")  # fmt: skip
    return worst


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--episodes", type=int, default=20, help="episodes served by the one worker (default 20)")
    parser.add_argument(
        "--backend",
        choices=("oracle", "transformers"),
        default="oracle",
        help="the LLM role's backend (the VLM role is always the oracle)",
    )
    parser.add_argument("--model", default="", help="the LLM role's model (default oracle, smollm2 for transformers)")
    parser.add_argument(
        "--t-max",
        type=float,
        default=0.0,
        help="time.t_max of each episode in simulated s (0: the configuration's default)",
    )
    parser.add_argument(
        "--max-growth-pct",
        type=float,
        default=10.0,
        help="fail when RSS or fds grow by this much after episode 1 (default 10)",
    )
    parser.add_argument(
        "--settle-s",
        type=float,
        default=5.0,
        help="after an episode, wait up to this long for the worker's descriptors to settle",
    )
    parser.add_argument("--episode-timeout", type=float, default=600.0, help="wall-clock limit of one episode (s)")
    parser.add_argument("--ready-timeout", type=float, default=300.0, help="seconds to wait for a worker to listen")
    args = parser.parse_args(argv)
    if args.episodes < 2:
        parser.error("--episodes must be at least 2 (growth is measured after episode 1)")
    args.model = args.model or ("oracle" if args.backend == "oracle" else "smollm2")
    return args


def on_sigterm(_signum: int, _frame: object) -> None:
    raise SystemExit(143)  # unwinds through the ``finally`` blocks that stop the children


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    signal.signal(signal.SIGTERM, on_sigterm)
    directory = Path(tempfile.mkdtemp(prefix="cc"))  # short: a unix socket path must stay under 108 bytes
    print(f"cpus={os.cpu_count()} load1={os.getloadavg()[0]:.2f} python={sys.version.split()[0]} dir={directory}")
    ok = False
    try:
        with contextlib.ExitStack() as stack:
            workers = [stack.enter_context(worker_process(args.model, args.backend, directory))]
            if args.model != "oracle":  # the VLM role, reached through the first worker
                workers.append(stack.enter_context(worker_process("oracle", "oracle", directory,
                                                                  connect=workers[0].endpoint)))  # fmt: skip
            for w in workers:
                wait_listening(w, args.ready_timeout)
            time.sleep(1.0)  # let the liveliness tokens and the workers' link settle
            rss, fds = soak(args, workers, directory)
        ok = True
    finally:
        if ok:
            shutil.rmtree(directory, ignore_errors=True)
        else:
            print(f"soak: logs kept in {directory}", file=sys.stderr, flush=True)
    verdict = "PASS" if max(rss, fds) < args.max_growth_pct else "FAIL"
    print(f"soak: episodes={args.episodes} rss_growth_pct={rss:.1f} fds_growth_pct={fds:.1f} {verdict}", flush=True)
    return 0 if verdict == "PASS" else 1


if __name__ == "__main__":
    sys.exit(main())
