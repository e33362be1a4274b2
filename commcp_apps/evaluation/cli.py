"""``commcp eval run | report RESULTS``: the benchmark at scale, then its report."""

from __future__ import annotations

import argparse
import asyncio
import os
import shlex
import sys
from pathlib import Path

from agents.methods import METHODS
from commcp_apps.evaluation.chaos import ChaosMonkey, parse_targets
from commcp_apps.evaluation.plan import (
    DEFAULT_SEEDS,
    QUICK_SCENES,
    Episode,
    PlanSpec,
    build_plan,
    check_overrides,
    parse_methods,
    scene_files,
)
from commcp_apps.evaluation.prefork import Prefork
from commcp_apps.evaluation.records import RECORDS_FILE
from commcp_apps.evaluation.runner import BenchOptions, run_bench
from commcp_apps.evaluation.shards import Shard, merge, write_manifest
from commcp_apps.evaluation.sweep import SWEEP_METHODS, check_levels, run_levels, shared_file_note, sweep_levels
from commcp_apps.up import SMALL_PROCESS_ENV
from commcp_runtime.config import RunConfig, load_config
from commcp_runtime.errors import CommCPError
from commcp_runtime.files import append_text, disk_errors


def results_dir(args: argparse.Namespace) -> Path:
    return Path(getattr(args, "out", None) or args.results)


def ensure_benchmark(data: Path, split: str) -> Path:
    """The split's directory, generating the benchmark files first when they are missing."""
    split_dir = data / split
    if not any(split_dir.glob("scene_*.json")):
        from commcp_apps.dataset import generate
        from sim_host.benchmark.files import DEFAULT_SEED

        print(
            f"[bench] {split_dir.resolve()} has no scenes: generating the benchmark into {data.resolve()}", flush=True
        )
        generate(data, 70, 20, DEFAULT_SEED)
    if not split_dir.is_dir():
        raise CommCPError(f"no split {split!r} in {data}")
    return split_dir


def method_list(args: argparse.Namespace) -> tuple[str, ...]:
    """``--methods``, or the default set: the sweep's three, else every method."""
    return parse_methods(args.methods or (SWEEP_METHODS if args.sweep else ",".join(METHODS)))


def plan_spec(args: argparse.Namespace, overrides: list[str]) -> PlanSpec:
    scenes = args.scenes if args.scenes is not None else (QUICK_SCENES if args.quick else None)
    seeds = args.seeds if args.seeds is not None else (1 if args.quick else DEFAULT_SEEDS)
    if seeds < 1 or (scenes is not None and scenes < 1) or args.robots < 1:
        raise CommCPError("--seeds, --scenes and --robots must be >= 1")
    load_config(None, overrides)  # reject bad overrides before anything starts or is written
    check_overrides(overrides)
    return PlanSpec(
        method_list(args), ensure_benchmark(Path(args.data), args.split), args.robots, seeds, scenes, tuple(overrides)
    )


def log_command(out: Path) -> None:
    """Append this invocation's command line to ``<results>/commands.txt`` (the report quotes it)."""
    append_text(out / "commands.txt", "commcp " + shlex.join(sys.argv[1:]) + "\n")


def run_main(args: argparse.Namespace, overrides: list[str]) -> int:
    if args.seed is not None or args.run is not None or args.config:
        raise CommCPError("bench sets the run id and seed per episode and takes overrides, not --seed/--run/--config")
    if args.jobs < 1 or args.timeout <= 0:
        raise CommCPError("--jobs must be >= 1 and --timeout > 0")
    if args.sweep:
        return sweep_main(args, overrides)
    out = results_dir(args)
    spec = plan_spec(args, overrides)
    print_paths(spec.split_dir, out)
    plan = sharded(build_plan(spec), out, args)
    return run_plan(plan, out, args, overrides, new_prefork(args))


def print_paths(split_dir: Path, out: Path) -> None:
    """Where the bench reads its scenes and writes its results, as absolute paths."""
    scenes = len(scene_files(split_dir, None))
    print(f"[bench] benchmark: {split_dir.resolve()} ({scenes} scenes; --data sets it)", flush=True)
    print(f"[bench] results: {out.resolve()} (episodes.jsonl, logs/; rerun to resume)", flush=True)


def sharded(plan: list[Episode], out: Path, args: argparse.Namespace) -> list[Episode]:
    """``--shard K/N``: this machine's share of the plan (``shard.json`` in ``out`` says which)."""
    if not args.shard:
        return plan
    shard = Shard.parse(args.shard)
    write_manifest(out, shard, plan)
    mine = shard.select(plan)
    print(f"[bench] shard {shard.index}/{shard.count}: {len(mine)} of the plan's {len(plan)} episodes", flush=True)
    return mine


def new_prefork(args: argparse.Namespace) -> Prefork | None:
    return None if args.fresh_processes else Prefork(dict(SMALL_PROCESS_ENV))


def run_plan(
    plan: list[Episode], out: Path, args: argparse.Namespace, overrides: list[str], prefork: Prefork | None
) -> int:
    """Run one plan into ``out`` (its records, logs and command line)."""
    cfg = load_config(None, overrides)
    chaos = chaos_monkey(args, out, cfg)
    print(
        f"[bench] {len(plan)} episodes into {out} ({args.jobs} at a time, timeout {args.timeout:.0f} s); "
        f"children's output under {out / 'logs'}",
        flush=True,
    )
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    log_command(out)
    workers = tuple(e for item in (args.worker_connect or ()) for e in item.split(",") if e)
    if workers:
        print(f"[bench] using the inference workers at {', '.join(workers)} (none started here)", flush=True)
    opts = BenchOptions(out, args.jobs, args.timeout, prefork, chaos=chaos, worker_endpoints=workers)
    return asyncio.run(run_bench(plan, opts, cfg.models.replicas))


def chaos_monkey(args: argparse.Namespace, out: Path, cfg: RunConfig) -> ChaosMonkey | None:
    """``--chaos-every``: the fault injector, with a warning where nothing will be restarted."""
    every = getattr(args, "chaos_every", 0.0) or 0.0
    if every == 0:
        return None
    targets = parse_targets(getattr(args, "chaos_targets", "workers,agents"))
    if "agents" in targets and cfg.supervise.agents == "never":
        print(
            "[bench] warning: chaos kills agents and --supervise.agents is 'never': killed robots are lost, "
            "not restarted",
            flush=True,
        )
    if "workers" in targets and (cfg.supervise.workers == "never" or cfg.models.replicas < 2):
        print(
            f"[bench] note: chaos kills workers with {cfg.models.replicas} replica(s) and restarts "
            f"'{cfg.supervise.workers}': queries wait for a replica (models.*.replica_wait_s)",
            flush=True,
        )
    monkey = ChaosMonkey(
        every,
        args.chaos_seed,
        targets,
        out / "chaos.jsonl",
        min_uptime_s=getattr(args, "chaos_min_uptime", -1.0),
        max_per_process=getattr(args, "chaos_max_per_process", 3),
    )
    print(
        f"[bench] chaos: a random {' or '.join(targets)} process up for {monkey.min_uptime_s:g} s or more is "
        f"killed every {every:g} s (seed {args.chaos_seed})",
        flush=True,
    )
    return monkey


def sweep_main(args: argparse.Namespace, overrides: list[str]) -> int:
    """``--sweep KIND``: one bench per level into ``RESULTS/<level>/``, checked before any starts."""
    out = results_dir(args)
    levels = sweep_levels(args.sweep, out, overrides)
    check_levels(levels, method_list(args), Path(args.data))
    specs = [plan_spec(args, list(level.overrides)) for level in levels]
    print_paths(specs[0].split_dir, out)
    plans = [sharded(build_plan(spec), level.results_dir, args) for spec, level in zip(specs, levels, strict=True)]
    note = shared_file_note(overrides)
    if note:
        print(note, flush=True)
    print(
        f"[bench] sweep {args.sweep}: {len(levels)} levels ({', '.join(lv.name for lv in levels)}), "
        f"{sum(map(len, plans))} episodes into {out}/<level>",
        flush=True,
    )
    log_command(out)
    prefork = new_prefork(args)  # one fork server for all levels: they run (and record) the code it imported
    return run_levels(
        levels, plans, lambda level, plan: run_plan(plan, level.results_dir, args, list(level.overrides), prefork)
    )


def report_main(args: argparse.Namespace, overrides: list[str]) -> int:
    if overrides:
        raise CommCPError(f"eval report takes one results directory and no overrides, got {' '.join(overrides)}")
    out = results_dir(args)
    if not out.is_dir():
        raise CommCPError(f"{out}: no such results directory")
    from commcp_apps.evaluation.report import write_report  # matplotlib: only once the input is good
    from commcp_apps.evaluation.sweep_report import is_sweep, write_sweep_report

    sweep = is_sweep(out)
    if not sweep and not (out / RECORDS_FILE).is_file():
        raise CommCPError(f"{out}: no {RECORDS_FILE} (run `commcp eval run {out}` first, or merge shards into it)")
    with disk_errors(out, "write the report into"):  # a full disk: one line, exit 2
        path = write_sweep_report(out) if sweep else write_report(out)
    print(f"[bench] report written to {path}")
    return 0


def merge_main(args: argparse.Namespace, overrides: list[str]) -> int:
    if overrides or not args.shards:
        raise CommCPError("usage: commcp eval merge OUT SHARD_DIR [SHARD_DIR ...] (no overrides)")
    out = results_dir(args)
    with disk_errors(out, "merge into"):
        summary = merge(out, [Path(p) for p in args.shards])
    print(summary.line(out), flush=True)
    print(f"[bench] next: commcp eval report {out}", flush=True)
    return 0 if not summary.missing else 1


def main(args: argparse.Namespace, overrides: list[str]) -> int:
    if args.action == "merge":
        return merge_main(args, overrides)
    if args.action == "run":
        return run_main(args, overrides)
    if args.action == "report":
        return report_main(args, overrides)
    sys.stderr.write(f"unknown bench action {args.action!r}\n")
    return 2
