"""``commcp dataset generate | summary``: write the MM-EQA benchmark files, or reprint
their summary (recomputed from the files, which validates them)."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from commcp_runtime.errors import CommCPError
from sim_host.benchmark.files import DEFAULT_SEED, write_split
from sim_host.benchmark.questions import QUESTIONS_PER_SCENE
from sim_host.benchmark.summary import render_markdown, summarize, write_summary

MAX_QUESTIONS = 256  # 64 robots (robots.count's limit) x 4


def generate(
    out: Path, test_scenes: int, calibration_scenes: int, seed: int, questions: int = QUESTIONS_PER_SCENE
) -> float:
    """Write both splits and the summary; returns the seconds it took."""
    if test_scenes < 0 or calibration_scenes < 0 or test_scenes + calibration_scenes == 0:
        raise CommCPError("scene counts must be >= 0 and not both 0")
    if not 1 <= questions <= MAX_QUESTIONS:
        raise CommCPError(f"--questions must be 1..{MAX_QUESTIONS}, got {questions}")
    start = time.perf_counter()
    for split, count in (("test", test_scenes), ("calibration", calibration_scenes)):
        if count:
            write_split(out, split, count, seed, lambda line: print(line, flush=True), questions)
    elapsed = time.perf_counter() - start
    extra = {} if questions == QUESTIONS_PER_SCENE else {"questions_per_scene": questions}
    write_summary(out, {"seed": seed, "generation_s": round(elapsed, 2), **extra})
    return elapsed


def generate_from_meshes(
    out: Path, scenes: Path, test_scenes: int | None, calibration_scenes: int | None, seed: int
) -> float:
    """Questions and calibration pairs for the mesh scenes under ``scenes``; the seconds it took."""
    from sim_host.benchmark.mesh_files import scene_dirs, write_mesh_splits

    count = len(scene_dirs(scenes))
    cal = calibration_scenes if calibration_scenes is not None else (count // 5 if test_scenes is None else 0)
    test = test_scenes if test_scenes is not None else count - cal
    if test < 0 or cal < 0 or test + cal == 0:
        raise CommCPError(f"{scenes}: {count} scenes; scene counts must be >= 0 and not both 0")
    start = time.perf_counter()
    write_mesh_splits(out, scenes, test, cal, seed, lambda line: print(line, flush=True))
    elapsed = time.perf_counter() - start
    write_summary(out, {"seed": seed, "source": "mesh", "scenes": str(scenes), "generation_s": round(elapsed, 2)})
    return elapsed


def main(args: argparse.Namespace, overrides: list[str]) -> int:
    if overrides:
        raise CommCPError(f"benchmark takes no config overrides, got {overrides}")
    out = Path(args.out)
    if args.action == "generate":
        seed = DEFAULT_SEED if getattr(args, "seed", None) is None else int(args.seed)
        test, cal = getattr(args, "test_scenes", None), getattr(args, "calibration_scenes", None)
        if getattr(args, "source", "procedural") == "mesh":
            if not getattr(args, "scenes", ""):
                raise CommCPError("--source mesh needs --scenes DIR (a folder of scene directories)")
            elapsed = generate_from_meshes(out, Path(args.scenes), test, cal, seed)
        else:
            questions = int(getattr(args, "questions", None) or QUESTIONS_PER_SCENE)
            elapsed = generate(out, 70 if test is None else int(test), 40 if cal is None else int(cal), seed, questions)
        print(render_markdown(summarize(out)))
        print(f"written to {out} in {elapsed:.1f} s (seed {seed})")
        return 0
    if args.action == "summary":
        print(render_markdown(summarize(out)))
        return 0
    raise CommCPError(f"unknown benchmark action {args.action!r}")
