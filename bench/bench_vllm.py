"""The relevance workload on the transformers and vLLM backends, side by side.

Usage: python bench/bench_vllm.py [--steps 3] [--objects 8] [--threads 2] [--model DIR]

Needs the ``vllm`` extra (docs/vllm.md); run it with that environment's python. In-process
(no worker, no bus: the backends alone). One step is what an agent sends per step in
CommCP's relevance reasoning (the prompts of ``bench/bench_prefix.py``: ``--objects``
observed objects against 2 partner requests, options A-D), as one ``choice_batch``. Each
backend runs the steps twice: ``first`` (prompts it has not seen) and ``repeat`` (the same
prompts again: what prefix caching keeps). The transformers backend runs first, then vLLM,
on the same prompts and the same model directory (``--model``, default the shipped SmolLM2
converted by :func:`inference_worker.backends.vllm_backend.model_directory`); the machine's
load average is printed beside each, since other processes on a shared machine shift them.

qps = prompts / wall time of the pass; p50 = the median step (one call) in ms;
|dp| = the largest option-probability difference between the two backends on the same
prompts (first pass).
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from pathlib import Path

import numpy as np

from bench.bench_prefix import steps
from inference_worker.backends.base import Backend, ChoiceItem, create_backend
from inference_worker.backends.transformers_backend import set_threads
from inference_worker.backends.vllm_backend import model_directory

Pass = tuple[float, float, np.ndarray]  # qps, p50 ms, probabilities


def run_pass(backend: Backend, work: list[list[ChoiceItem]]) -> Pass:
    times, rows = [], []
    for step in work:
        start = time.perf_counter()
        rows.extend(backend.choice_batch(step))
        times.append(time.perf_counter() - start)
    prompts = sum(len(s) for s in work)
    return prompts / sum(times), statistics.median(times) * 1000, np.array(rows)


def measure(name: str, backend: Backend, work: list[list[ChoiceItem]]) -> dict[str, Pass]:
    backend.choice_batch(work[0][:1])  # the first call pays one-time costs
    out = {"first": run_pass(backend, work), "repeat": run_pass(backend, work)}
    print(f"[{name}] done, load average {os.getloadavg()[0]:.2f}", flush=True)
    return out


def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=3)
    parser.add_argument("--objects", type=int, default=8)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--model", default="", help="a vLLM model directory (default: the converted SmolLM2)")
    return parser.parse_args()


def main() -> None:
    args = parse_args()
    directory = Path(args.model) if args.model else model_directory(None)
    work = steps(args.steps, args.objects)
    print(f"{sum(len(s) for s in work)} prompts in {len(work)} steps; load average {os.getloadavg()[0]:.2f}")
    set_threads(args.threads)
    transformers = create_backend("transformers", model=str(directory), device="cpu", threads=args.threads)
    results = {"transformers": measure("transformers", transformers, work)}
    del transformers
    start = time.perf_counter()
    vllm = create_backend("vllm", model=str(directory), device="cpu", threads=args.threads)
    print(f"[vllm] engine started in {time.perf_counter() - start:.1f} s", flush=True)
    results["vllm"] = measure("vllm", vllm, work)
    vllm.close()  # type: ignore[attr-defined]
    report(results)


def report(results: dict[str, dict[str, Pass]]) -> None:
    diff = float(np.abs(results["vllm"]["first"][2] - results["transformers"]["first"][2]).max())
    print("\n| backend | pass | prompts/s | p50 step ms |\n|---|---|---:|---:|")
    for name, passes in results.items():
        for label, (qps, p50, _) in passes.items():
            print(f"| {name} | {label} | {qps:.1f} | {p50:.0f} |")
    print(f"\nlargest |dp| vllm vs transformers on identical prompts: {diff:.2e}")


if __name__ == "__main__":
    main()
