"""``commcp dataset generate | summary``: write the MM-EQA benchmark files, or reprint
their summary (recomputed from the files, which validates them)."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from commcp_runtime.errors import CommCPError
from sim_host.benchmark.files import DEFAULT_SEED, write_split
from sim_host.benchmark.summary import render_markdown, summarize, write_summary


def generate(out: Path, test_scenes: int, calibration_scenes: int, seed: int) -> float:
    """Write both splits and the summary; returns the seconds it took."""
    if test_scenes < 0 or calibration_scenes < 0 or test_scenes + calibration_scenes == 0:
        raise CommCPError("scene counts must be >= 0 and not both 0")
    start = time.perf_counter()
    for split, count in (("test", test_scenes), ("calibration", calibration_scenes)):
        if count:
            write_split(out, split, count, seed, lambda line: print(line, flush=True))
    elapsed = time.perf_counter() - start
    write_summary(out, {"seed": seed, "generation_s": round(elapsed, 2)})
    return elapsed


def main(args: argparse.Namespace, overrides: list[str]) -> int:
    if overrides:
        raise CommCPError(f"benchmark takes no config overrides, got {overrides}")
    out = Path(args.out)
    if args.action == "generate":
        seed = DEFAULT_SEED if getattr(args, "seed", None) is None else int(args.seed)
        elapsed = generate(out, int(args.test_scenes), int(args.calibration_scenes), seed)
        print(render_markdown(summarize(out)))
        print(f"written to {out} in {elapsed:.1f} s (seed {seed})")
        return 0
    if args.action == "summary":
        print(render_markdown(summarize(out)))
        return 0
    raise CommCPError(f"unknown benchmark action {args.action!r}")
