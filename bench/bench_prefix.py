"""The relevance workload on the transformers backend: prefix KV-cache reuse versus the plain path.

Usage: python bench/bench_prefix.py [--steps 3] [--objects 8] [--rounds 2] [--threads 1,2]
                                    [--orders paper,request-first]

In-process (no worker, no bus: this measures the backend alone). One "step" is what an
agent sends per step in CommCP's relevance reasoning: the choice prompt of
``agents.prompts.relevance_choice_user`` (system "one letter") for every observed object
against every partner request (``--objects`` x 2 requests, no analysis text), options A-D,
as the agent's ``choice-batch`` delivers them, in each prompt order of ``--orders``
(``agent.relevance_prompt``: ``paper`` names the object first, ``request-first`` puts the
part a step's prompts share first). Configurations, interleaved in every round
(order reversed every other round, so load drift from other processes hits them alike):

- ``before-1``: the backend's choice path as it was before this change, one prompt at a
  time (logits at every position, a KV cache built and dropped);
- ``plain-1``: prefix cache off, one prompt per forward pass (plain transformers, one at a time);
- ``plain-batch``: prefix cache off, a step's prompts as one left-padded batch;
- ``prefix-1``: prefix cache on, one prompt per call (reuse across calls only);
- ``prefix-batch``: prefix cache on, a step's prompts as one batch.

Each is run at every ``--threads`` count (``torch.set_num_threads``) and prompt order. qps =
prompts / wall time; latency = one call (one prompt for ``-1``, one step for ``-batch``);
the speed-ups are against ``before-1`` and ``plain-1`` of the same order and thread count
(the same prompt texts): ratios of the medians, and for ``plain-1`` also the median and
range of the ratios within each round (robust to load that drifts between rounds);
|dp| = the largest probability difference from ``before-1`` of the same order and thread
count, in the same round. Steps draw their objects from a fixed list of 32 (no
randomness; no prompt repeats within 4 steps of 8 objects), so every configuration sees
the same prompts.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import numpy as np
import torch

from agents.prompts import ONE_LETTER_SYSTEM, relevance_choice_user
from commcp_runtime.config.sections import RELEVANCE_PROMPTS
from inference_worker.backends.base import ChoiceItem
from inference_worker.backends.image_text import softmax_at
from inference_worker.backends.transformers_backend import TransformersBackend

OBJECTS = ("chair", "sofa", "bathtub", "kitchen counter", "pillow", "television", "toilet", "bed", "lamp",
           "fridge", "sink", "towel rack", "dining table", "bookshelf", "plant", "wardrobe", "mirror",
           "shower", "desk", "armchair", "microwave", "oven", "stove", "cabinet", "curtain", "rug", "painting",
           "clock", "vase", "laptop", "dresser", "washing machine")  # fmt: skip
REQUESTS = ("a towel", "a nightstand")
MODES = ("before-1", "plain-1", "plain-batch", "prefix-1", "prefix-batch")
LETTERS = ("A", "B", "C", "D")
Key = tuple[int, str, str]  # threads, prompt order, mode


def steps(n_steps: int, n_objects: int, order: str = "paper") -> list[list[ChoiceItem]]:
    out = []
    for s in range(n_steps):
        seen = [f"a {OBJECTS[(s * n_objects + k) % len(OBJECTS)]}" for k in range(n_objects)]
        user = [relevance_choice_user(o, r, "", order) for r in REQUESTS for o in seen]
        out.append([ChoiceItem(messages=(("system", ONE_LETTER_SYSTEM), ("user", u)), options=LETTERS) for u in user])
    return out


def before_choice(backend: TransformersBackend, items: list[ChoiceItem]) -> list[list[float]]:
    """The text choice path before prefix reuse: every position's logits, default cache."""
    prompts = [backend.prompt_text(item.messages) for item in items]
    option_ids = [backend.option_token_ids(p, it.options) for p, it in zip(prompts, items, strict=True)]
    batch = backend._left_pad([backend._encode(p) for p in prompts])
    with torch.inference_mode():
        out = backend.model(input_ids=batch.ids, attention_mask=batch.mask, position_ids=batch.positions)
        last = out.logits[:, -1, :].float().cpu()
    return [softmax_at(last[row], ids) for row, ids in enumerate(option_ids)]


def run(backend: TransformersBackend, mode: str, work: list[list[ChoiceItem]]) -> tuple[float, list[float], np.ndarray]:
    """(seconds, per-call latencies, probabilities) of one configuration over all steps."""
    cache = backend.prefix_cache
    if mode.startswith(("plain", "before")):
        backend.prefix_cache = None
    elif cache is not None:
        cache.clear()  # every prefix run starts cold: the first step pays for its prefix
    latencies, probs = [], []
    start = time.perf_counter()
    try:
        for items in work:
            calls = [items] if mode.endswith("batch") else [[item] for item in items]
            for call in calls:
                t = time.perf_counter()
                probs += before_choice(backend, call) if mode.startswith("before") else backend.choice_batch(call)
                latencies.append(time.perf_counter() - t)
    finally:
        backend.prefix_cache = cache
    return time.perf_counter() - start, latencies, np.array(probs)


def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=3)
    parser.add_argument("--objects", type=int, default=8, help="objects per step (x 2 requests = prompts)")
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument(
        "--threads", type=lambda s: [int(x) for x in s.split(",")], default=[len(os.sched_getaffinity(0))]
    )
    parser.add_argument("--orders", type=lambda s: s.split(","), default=list(RELEVANCE_PROMPTS))
    parser.add_argument("--modes", type=lambda s: s.split(","), default=list(MODES))
    return parser.parse_args()


def main() -> None:
    args = parse_args()
    print(f"cpus={os.cpu_count()} uptime load={os.getloadavg()} torch={torch.__version__}", flush=True)
    backend = TransformersBackend(device="cpu")
    assert backend.prefix_cache is not None, "prefix cache unavailable for this model"
    work = {order: steps(args.steps, args.objects, order) for order in args.orders}
    backend.choice_batch(work[args.orders[0]][0][:2])  # warm-up
    modes = ["before-1", *(m for m in args.modes if m != "before-1")]  # |dp| is against before-1
    configs = [(t, o, m) for t in args.threads for o in args.orders for m in modes]
    qps: dict[Key, list[float]] = {}
    lat: dict[Key, list[float]] = {}
    dp: dict[Key, float] = {}
    loads = [os.getloadavg()[0]]
    for r in range(args.rounds):
        got: dict[Key, np.ndarray] = {}
        for key in configs if r % 2 == 0 else configs[::-1]:
            torch.set_num_threads(key[0])
            seconds, latencies, probs = run(backend, key[2], work[key[1]])
            qps.setdefault(key, []).append(len(probs) / seconds)
            lat.setdefault(key, []).extend(latencies)
            got[key] = probs
            loads.append(os.getloadavg()[0])
            print(f"  round {r + 1} threads={key[0]} {key[1]:13s} {key[2]:12s} qps={len(probs) / seconds:6.2f} "
                  f"load1={loads[-1]:.2f}", flush=True)  # fmt: skip
        for key, probs in got.items():  # against this round's before-1 of the same order and threads
            diff = float(np.abs(probs - got[(key[0], key[1], "before-1")]).max())
            dp[key] = max(dp.get(key, 0.0), diff)
    if len(args.orders) == 2:
        order_effect(
            got[(args.threads[0], args.orders[0], "before-1")], got[(args.threads[0], args.orders[1], "before-1")]
        )
    report(configs, qps, lat, dp, args.steps * args.objects * len(REQUESTS))
    print(f"load average (1 min) during the run: {min(loads):.2f}-{max(loads):.2f}; after: {os.getloadavg()}")


def order_effect(first: np.ndarray, second: np.ndarray) -> None:
    """How much the LLM's answer depends on the prompt order (the same pairs, the plain path)."""
    diff = np.abs(first - second)
    same = float(np.mean(first.argmax(axis=1) == second.argmax(axis=1)))
    print(f"prompt order effect (before-1, same pairs): |dp| mean {diff.mean():.3f} max {diff.max():.3f}; "
          f"p(A) mean {first[:, 0].mean():.3f} vs {second[:, 0].mean():.3f}; same top option {same:.0%}")  # fmt: skip


def report(
    configs: list[Key], qps: dict[Key, list[float]], lat: dict[Key, list[float]], dp: dict[Key, float], prompts: int
) -> None:
    print(f"\n{prompts} prompts per run; qps = median over rounds (range); latency per call (ms)")
    print(f"{'threads':>7} {'order':13s} {'mode':12s} {'qps':>6} {'range':>11} {'p50 ms':>7} {'p90 ms':>7} "
          f"{'vs before-1':>11} {'vs plain-1':>10} {'per round':>17} {'max|dp|':>9}")  # fmt: skip
    for key in configs:
        threads, order, mode = key
        q = statistics.median(qps[key])
        base = statistics.median(qps[(threads, order, "before-1")])
        plain = qps.get((threads, order, "plain-1"))
        paired = [a / b for a, b in zip(qps[key], plain, strict=True)] if plain else []  # per round
        vs_plain = (
            f"{q / statistics.median(plain):9.2f}x {statistics.median(paired):5.2f}x "
            f"({min(paired):.2f}-{max(paired):.2f})"
            if plain
            else f"{'-':>28}"
        )
        ms = np.array(lat[key]) * 1000
        print(f"{threads:>7} {order:13s} {mode:12s} {q:6.2f} {min(qps[key]):5.2f}-{max(qps[key]):5.2f} "
              f"{np.percentile(ms, 50):7.0f} {np.percentile(ms, 90):7.0f}"
              f" {q / base:10.2f}x {vs_plain} {dp[key]:9.1e}")  # fmt: skip


if __name__ == "__main__":
    main()
