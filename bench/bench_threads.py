"""One relevance ``choice`` prompt, plain path, in-process: 1 versus 2 torch threads.

Usage: python bench/bench_threads.py [--rounds 5]

Each round runs 3 calls per configuration, interleaved: threads 1 and 2, each without and
with a 5 ms busy Python thread started just before the call (a stand-in for the Zenoh and
event-loop work that runs when a query arrives). Prints the median, min and max per
configuration and the load average after each round: on cores shared with other work the
two-thread figures spread widely (OpenMP threads wait at barriers for a descheduled sibling).
"""

from __future__ import annotations

import argparse
import os
import statistics
import threading
import time

import torch

from agents.prompts import ONE_LETTER_SYSTEM, relevance_choice_user
from inference_worker.backends.base import ChoiceItem
from inference_worker.backends.transformers_backend import TransformersBackend


def spin(ms: float) -> None:
    end = time.perf_counter() + ms / 1000
    while time.perf_counter() < end:
        pass


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rounds", type=int, default=5)
    args = parser.parse_args()
    backend = TransformersBackend(device="cpu", prefix_cache=False)
    user = relevance_choice_user("a chair", "a towel", "")
    item = ChoiceItem(messages=(("system", ONE_LETTER_SYSTEM), ("user", user)), options=("A", "B", "C", "D"))
    backend.choice_batch([item])
    res: dict[tuple[int, int], list[float]] = {}
    for rnd in range(args.rounds):
        for threads in (1, 2):
            torch.set_num_threads(threads)
            for burst in (0, 5):
                for _ in range(3):
                    th = threading.Thread(target=spin, args=(burst,)) if burst else None
                    if th is not None:
                        th.start()
                    t = time.perf_counter()
                    backend.choice_batch([item])
                    res.setdefault((threads, burst), []).append(time.perf_counter() - t)
                    if th is not None:
                        th.join()
                    time.sleep(0.02)
        print(f"round {rnd + 1} load1={os.getloadavg()[0]:.2f}", flush=True)
    for (threads, burst), v in sorted(res.items()):
        print(f"threads={threads} burst={burst}ms  median {statistics.median(v) * 1000:.0f} ms  "
              f"min {min(v) * 1000:.0f}  max {max(v) * 1000:.0f}  n={len(v)}")  # fmt: skip


if __name__ == "__main__":
    main()
