"""Inference worker benchmark: ``choice`` throughput and latency, batched versus batching off.

Usage: python bench/bench_worker.py [--seconds S] [--rounds N] [--clients 1,4,16] [--backends transformers,oracle]
       [--worker-flags "--models.llm.prefix_cache=false --models.llm.threads=1"]

The relevance workload (prefix reuse against the plain path, in-process) is
``bench/bench_prefix.py``. The answer prompts here repeat, so with the worker's prefix cache on
(the default) most of each prompt is a cache hit; pass ``--worker-flags=--models.llm.prefix_cache=false`` to
measure full forward passes.

For each backend the script starts two worker processes at once, each listening on a Unix socket of its own
(``python -m commcp_apps worker --models.llm.backend=B --max-batch 16 --batch-window-ms 5`` and
the same with ``--max-batch 1``, i.e. batching off), under the model names
``smollm2-b16`` / ``smollm2-b1`` (both load the default SmolLM2-135M-Instruct; the name
only routes the queries), and stops them on every path. Clients are asyncio tasks in
this process, each with its own :class:`InferenceClient` on one shared Bus, issuing
sequential ``choice`` queries: an EUC-style answer prompt (system "one letter" + a view
description, a question and choices A-D; 68-71 tokens of user text, 89-92 with the chat
template) with options A-D. Configurations are interleaved (batched and unbatched
alternate, order flipped every round) so drift from other load on the shared CPUs hits
both modes alike; each runs ``--warmup`` s unmeasured, then ``--seconds`` s measured.
qps counts the queries completed inside the measured window; latency is the client's
``await choice()``; mean batch = queries / batches, from the batch size in each reply.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO, TypeVar

import numpy as np

from agents.prompts import ANSWER_SUFFIX, ONE_LETTER_SYSTEM
from commcp_apps.launcher import local_hub, socket_dir
from commcp_runtime.bus import Bus, BusConfig
from commcp_runtime.errors import CommCPError
from commcp_runtime.inference import InferenceClient, chat
from commcp_runtime.schema import ChatMessage

ROOT = Path(__file__).resolve().parent.parent
R = TypeVar("R")
OPTIONS = ("A", "B", "C", "D")
ORACLE_CONTEXT = {"kind": "object_relevance", "observed": {"category": "pillow"},
                  "request": {"qid": "q0", "target_categories": ["bed"]}}  # fmt: skip
QUESTIONS = (
    ("a white bed, a brown nightstand, a grey lamp (on), a blue pillow, a green plant",
     "Which room is the blue pillow in?", ("bedroom", "kitchen", "living room", "bathroom")),
    ("a black sofa, a wooden coffee table, a red cushion, a silver television, a rug",
     "What colour is the cushion on the sofa?", ("red", "blue", "green", "yellow")),
    ("a white fridge, a grey oven, a brown cabinet (open), a black kettle, a sink",
     "Is the kitchen cabinet open or closed?", ("open", "closed", "broken", "missing")),
    ("a wooden dining table, four brown chairs, a white vase, a green plant, a lamp",
     "How many chairs are around the dining table?", ("two", "three", "four", "six")),
)  # fmt: skip


def answer_messages(i: int) -> tuple[ChatMessage, ...]:
    seen, question, choices = QUESTIONS[i % len(QUESTIONS)]
    lines = "\n".join(f"{letter}. {choice}" for letter, choice in zip(OPTIONS, choices, strict=True))
    user = f"In the current view you see: {seen}.\nQuestion: {question}\n{lines}\n{ANSWER_SUFFIX}"
    return chat(ONE_LETTER_SYSTEM, user)


# --- worker processes ----------------------------------------------------------------


@dataclass(frozen=True)
class Mode:
    backend: str
    max_batch: int

    @property
    def label(self) -> str:
        return "batched" if self.max_batch > 1 else "unbatched"

    @property
    def model(self) -> str:
        # "oracle-<name>" would select a stand-in profile: the oracle's bench names are "stand-in-b16" etc.
        return f"{'smollm2' if self.backend == 'transformers' else 'stand-in'}-b{self.max_batch}"


@dataclass
class Worker:
    mode: Mode
    endpoint: str
    proc: subprocess.Popen[bytes]
    log: IO[bytes]

    def tail(self, lines: int = 15) -> str:
        self.log.flush()
        text = Path(self.log.name).read_text(errors="replace").splitlines()
        return "\n".join(text[-lines:])


def worker_argv(mode: Mode, endpoint: str, window_ms: float, extra: str = "") -> list[str]:
    return [*_worker_base(mode, endpoint, window_ms), *extra.split()]


def _worker_base(mode: Mode, endpoint: str, window_ms: float) -> list[str]:
    return [sys.executable, "-m", "commcp_apps", "worker", f"--models.llm.name={mode.model}",
            f"--models.llm.backend={mode.backend}", "--max-batch", str(mode.max_batch),
            "--batch-window-ms", str(window_ms), "--replica", mode.model, "--listen", endpoint,
            "--log-level", "WARNING"]  # fmt: skip


@contextlib.contextmanager
def worker_process(mode: Mode, window_ms: float, extra: str = "") -> Iterator[Worker]:
    """One worker replica as a child process (own session), always stopped on exit."""
    with socket_dir() as sockets, tempfile.NamedTemporaryFile(prefix=f"bench-{mode.model}-", suffix=".log") as log:
        endpoint = local_hub(sockets, "worker")  # the worker binds it itself
        argv = worker_argv(mode, endpoint, window_ms, extra)
        print(f"  start: {' '.join(argv[1:])}")
        proc = subprocess.Popen(argv, cwd=ROOT, stdout=log, stderr=subprocess.STDOUT, start_new_session=True,
                                env={**os.environ, "PYTHONUNBUFFERED": "1"})  # fmt: skip
        try:
            yield Worker(mode, endpoint, proc, log)
        finally:
            stop_child(proc)


def stop_child(proc: subprocess.Popen[bytes]) -> None:
    for sig in (signal.SIGTERM, signal.SIGKILL):
        if proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, sig)
        try:
            proc.wait(timeout=10)
            return
        except subprocess.TimeoutExpired:
            continue


async def wait_ready(client: InferenceClient, worker: Worker, timeout: float) -> None:
    """Wait for the worker's liveliness token; fail at once if its process died."""
    deadline = time.monotonic() + timeout
    while True:
        with contextlib.suppress(CommCPError):
            await client.wait_ready(2.0)
            return
        if worker.proc.poll() is not None:
            raise CommCPError(f"worker {worker.mode.model} exited ({worker.proc.returncode}):\n{worker.tail()}")
        if time.monotonic() > deadline:
            raise CommCPError(f"worker {worker.mode.model} not ready after {timeout:.0f} s:\n{worker.tail()}")


# --- clients --------------------------------------------------------------------------


class BatchSizeClient(InferenceClient):
    """An InferenceClient that keeps the last reply's batch size (ChoiceResult drops it)."""

    last_batch_size = 0

    async def _ask(self, kind: str, payload: bytes, decode: Callable[[bytes], R]) -> R:
        reply = await super()._ask(kind, payload, decode)  # type: ignore[type-var]
        self.last_batch_size = int(getattr(reply, "batch_size", 0))
        return reply


@dataclass(frozen=True)
class Done:
    end: float
    latency: float
    batch_size: int
    compute_s: float


async def client_loop(client: BatchSizeClient, first: int, stop_at: float, out: list[Done]) -> None:
    i = first
    while time.perf_counter() < stop_at:
        start = time.perf_counter()
        result = await client.choice(answer_messages(i), OPTIONS, ORACLE_CONTEXT, seed=i)
        end = time.perf_counter()
        out.append(Done(end, end - start, client.last_batch_size, result.compute_s))
        i += 1


@dataclass(frozen=True)
class Measured:
    qps: float
    latencies: list[float]
    batch_sizes: list[int]
    compute_s: list[float]


async def run_config(clients: list[BatchSizeClient], warmup: float, seconds: float) -> Measured:
    t0 = time.perf_counter() + warmup
    t1 = t0 + seconds
    done: list[Done] = []
    await asyncio.gather(*(client_loop(c, 1000 * k, t1, done) for k, c in enumerate(clients)))
    kept = [d for d in done if t0 <= d.end <= t1]
    return Measured(len(kept) / seconds, [d.latency for d in kept], [d.batch_size for d in kept],
                    [d.compute_s for d in kept])  # fmt: skip


# --- the run ---------------------------------------------------------------------------


@dataclass
class Cell:
    """All rounds of one (backend, clients, mode) configuration."""

    qps: list[float]
    latencies: list[float]
    batch_sizes: list[int]
    compute_s: list[float]

    def add(self, m: Measured) -> None:
        self.qps.append(m.qps)
        self.latencies += m.latencies
        self.batch_sizes += m.batch_sizes
        self.compute_s += m.compute_s


Key = tuple[str, int, str]  # backend, clients, mode label


async def bench_backend(backend: str, args: argparse.Namespace, seconds: float) -> dict[Key, Cell]:
    modes = [Mode(backend, args.max_batch), Mode(backend, 1)]
    with contextlib.ExitStack() as stack:
        extra = args.worker_flags if backend == "transformers" else ""
        workers = [stack.enter_context(worker_process(m, args.window_ms, extra)) for m in modes]
        cells = await with_clients(backend, workers, args, seconds)
    return cells


async def with_clients(
    backend: str, workers: list[Worker], args: argparse.Namespace, seconds: float
) -> dict[Key, Cell]:
    config = BusConfig(listen=(), connect=tuple(w.endpoint for w in workers), connect_timeout_s=0)  # ready check below
    async with await Bus.open(config) as bus:
        pools = {w.mode: [BatchSizeClient(bus, w.mode.model, "bench", f"c{k}", timeout=300.0)
                          for k in range(max(args.clients))] for w in workers}  # fmt: skip
        start = time.perf_counter()
        for w in workers:
            await wait_ready(pools[w.mode][0], w, args.ready_timeout)
        print(f"  {backend}: workers ready after {time.perf_counter() - start:.1f} s", flush=True)
        return await interleave(backend, pools, args, seconds)


async def interleave(
    backend: str, pools: dict[Mode, list[BatchSizeClient]], args: argparse.Namespace, seconds: float
) -> dict[Key, Cell]:
    cells: dict[Key, Cell] = {}
    modes = list(pools)
    for r in range(args.rounds):
        for n in args.clients:
            for mode in modes if r % 2 == 0 else modes[::-1]:
                measured = await run_config(pools[mode][:n], args.warmup, seconds)
                cells.setdefault((backend, n, mode.label), Cell([], [], [], [])).add(measured)
                print(
                    f"  round {r + 1} {backend:12s} clients={n:2d} {mode.label:9s} qps={measured.qps:7.1f} "
                    f"load1={os.getloadavg()[0]:.2f}",
                    flush=True,
                )
    return cells


# --- report -----------------------------------------------------------------------------


def pct_ms(values: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(values) * 1000.0, q)) if values else float("nan")


def mean_batch(sizes: list[int]) -> float:
    """Queries per batch: each query reports its batch's size, so batches = sum(1 / size)."""
    batches = sum(1.0 / s for s in sizes if s > 0)
    return len(sizes) / batches if batches else float("nan")


def cell_row(key: Key, cell: Cell) -> list[str]:
    backend, n, label = key
    spread = f"{min(cell.qps):.1f}-{max(cell.qps):.1f}"
    return [backend, str(n), label, f"{statistics.median(cell.qps):.1f}", spread, f"{pct_ms(cell.latencies, 50):.0f}",
            f"{pct_ms(cell.latencies, 99):.0f}", f"{mean_batch(cell.batch_sizes):.1f}",
            f"{pct_ms(cell.compute_s, 50):.1f}", str(len(cell.latencies))]  # fmt: skip


def print_table(title: str, headers: list[str], rows: list[list[str]]) -> None:
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(headers)]
    print(f"\n{title}")
    for row in (headers, ["-" * w for w in widths], *rows):
        print("  ".join(c.rjust(w) if j >= 3 else c.ljust(w) for j, (c, w) in enumerate(zip(row, widths, strict=True))))


def report(cells: dict[Key, Cell], args: argparse.Namespace) -> None:
    headers = ["backend", "clients", "mode", "qps", "qps range", "p50 ms", "p99 ms", "mean batch",
               "compute p50 ms", "n"]  # fmt: skip
    rows = [cell_row(k, cells[k]) for k in sorted(cells, key=lambda k: (k[0] != "transformers", k[1], k[2]))]
    print_table(f"choice() on {args.max_batch}-batch (window {args.window_ms:g} ms) vs batching off; "
                f"qps = median of {args.rounds} rounds", headers, rows)  # fmt: skip
    ratio_rows = []
    for backend, n in sorted({(k[0], k[1]) for k in cells}, key=lambda k: (k[0] != "transformers", k[1])):
        b, u = cells[(backend, n, "batched")], cells[(backend, n, "unbatched")]
        qps_ratio = statistics.median(b.qps) / statistics.median(u.qps)
        p50_ratio = pct_ms(b.latencies, 50) / pct_ms(u.latencies, 50)
        ratio_rows.append([backend, str(n), "", f"{qps_ratio:.2f}x", f"{p50_ratio:.2f}x"])
    print_table("batched / unbatched", ["backend", "clients", "", "qps ratio", "p50 ratio"], ratio_rows)


def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seconds", type=float, default=20.0, help="measured seconds per configuration and round")
    parser.add_argument("--oracle-seconds", type=float, default=6.0, help="the same for the oracle backend")
    parser.add_argument("--warmup", type=float, default=2.0, help="unmeasured seconds before each measurement")
    parser.add_argument("--rounds", type=int, default=2, help="rounds over all configurations")
    parser.add_argument("--clients", type=lambda s: [int(x) for x in s.split(",")], default=[1, 4, 16])
    parser.add_argument("--backends", default="transformers,oracle", help="comma separated: transformers, oracle")
    parser.add_argument("--max-batch", type=int, default=16, help="batched mode's --max-batch")
    parser.add_argument("--window-ms", type=float, default=5.0, help="--batch-window-ms of both workers")
    parser.add_argument(
        "--worker-flags", default="", help="extra transformers worker flags, e.g. '--models.llm.prefix_cache=false'"
    )
    parser.add_argument("--ready-timeout", type=float, default=240.0, help="seconds to wait for a worker to load")
    return parser.parse_args()


async def bench(args: argparse.Namespace) -> dict[Key, Cell]:
    cells: dict[Key, Cell] = {}
    for backend in args.backends.split(","):
        seconds = args.oracle_seconds if backend == "oracle" else args.seconds
        cells.update(await bench_backend(backend, args, seconds))
    return cells


def main() -> None:
    args = parse_args()
    print(f"cpus={os.cpu_count()} load1={os.getloadavg()[0]:.2f} python={sys.version.split()[0]}")
    cells = asyncio.run(bench(args))
    report(cells, args)
    print(f"\nload1 after={os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
