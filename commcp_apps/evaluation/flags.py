"""The flags of ``commcp eval run | report | merge``: one subcommand each, each listing its own.

``run`` takes the plan (methods, scenes, seeds, the benchmark's ``--data``), how it runs
(jobs, limits, ``--quick``, ``--shard``, ``--sweep``) and the fault injection; ``report``
and ``merge`` take only their directories. Every invocation of the one-parser days still
parses: ``eval ACTION RESULTS ...`` with the same flags in any order.
"""

from __future__ import annotations

import argparse

from commcp_apps.evaluation.sweep import LLM_LEVELS, SWEEPS

DEFAULT_RESULTS = "results/bench"
DEFAULT_DATA = "data/mmeqa"
DATA_HELP = (
    f"benchmark directory, relative to the current directory (default {DEFAULT_DATA}, the default of "
    "`commcp dataset generate --out`); when it holds no scenes, the default benchmark (70 test + 20 "
    "calibration scenes, about 4 s) is generated there first. eval run prints the paths it reads and writes"
)


def add_eval_arguments(ev: argparse.ArgumentParser) -> None:
    """``eval``'s subcommands: ``run``, ``report``, ``merge`` (``args.action`` names the one given)."""
    from commcp_runtime.config.help import keys_epilog

    sub = ev.add_subparsers(dest="action", required=True, metavar="ACTION")
    run = sub.add_parser(
        "run",
        help="run the benchmark's episodes (resumable) into RESULTS",
        description="Run the benchmark's episodes into RESULTS (episodes.jsonl, logs/); rerun to resume.\n"
        "Overrides (--KEY=VALUE) apply to every episode.",
        epilog=keys_epilog(None),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    _results(run, "results directory: episodes.jsonl, logs/, commands.txt")
    _plan_flags(run)
    _run_flags(run)
    _chaos_flags(run)
    _common(run, hidden=True)
    report = sub.add_parser(
        "report",
        help="write RESULTS/report.md and its figures",
        description="Write RESULTS/report.md and its PNG figures from RESULTS/episodes.jsonl "
        "(a sweep directory: one report per level and sweep.png).",
    )
    _results(report, "results directory of `eval run` or `eval merge`")
    report.add_argument("--data", help=argparse.SUPPRESS)  # accepted, unused: the records name their scenes
    _common(report)
    merge = sub.add_parser(
        "merge",
        help="join the shards' results directories into TARGET",
        description="Join the results directories of `eval run --shard K/N` into TARGET, checking that "
        "they are shards of one plan; then `commcp eval report TARGET`.",
    )
    merge.add_argument("results", metavar="TARGET", help="the merged results directory (created)")
    merge.add_argument("shards", nargs="*", metavar="SHARD_DIR", help="the shards' results directories")
    _common(merge)


def _results(parser: argparse.ArgumentParser, meaning: str) -> None:
    parser.add_argument("results", nargs="?", default=DEFAULT_RESULTS, metavar="RESULTS", help=meaning)
    parser.add_argument("--out", metavar="RESULTS", help=f"the results directory (default {DEFAULT_RESULTS})")


def _common(parser: argparse.ArgumentParser, hidden: bool = False) -> None:
    """``--log-level``; on ``run``, ``--config/--run/--seed``, hidden: refused with a reason."""
    parser.add_argument("--log-level", default="INFO", help="DEBUG, INFO, WARNING (default INFO)")
    if hidden:
        for flag in ("--config", "--run"):
            parser.add_argument(flag, help=argparse.SUPPRESS)
        parser.add_argument("--seed", type=int, help=argparse.SUPPRESS)


def _plan_flags(ev: argparse.ArgumentParser) -> None:
    """What to run: the methods, scenes and seeds, and where the benchmark is."""
    ev.add_argument(
        "--methods", help="comma-separated methods (default: all six; commcp,no-cp,com-control with --sweep)"
    )
    ev.add_argument("--split", default="test", help="benchmark split: test or calibration (default test)")
    ev.add_argument("--robots", type=int, default=2, help="robots per episode (default 2)")
    ev.add_argument("--seeds", type=int, help="seeds per (method, scene) (default 3; 1 with --quick)")
    ev.add_argument("--scenes", type=int, help="first N scenes of the split (default all; 3 with --quick)")
    ev.add_argument("--data", default=DEFAULT_DATA, metavar="DIR", help=DATA_HELP)


def _run_flags(ev: argparse.ArgumentParser) -> None:
    """How it runs: limits, parallelism, the smoke preset, a sweep over levels."""
    ev.add_argument("--timeout", type=float, default=300.0, help="hard per-episode wall-clock limit (s)")
    ev.add_argument(
        "--jobs", type=int, default=3, help="episodes run side by side (default 3: fastest measured on 2 cores)"
    )
    ev.add_argument("--quick", action="store_true", help="3 scenes, 1 seed (smoke preset)")
    ev.add_argument(
        "--worker-connect",
        action="append",
        metavar="ENDPOINT",
        help="use the inference workers reachable at this Zenoh endpoint (e.g. a router, tcp/HOST:7447; "
        "repeatable) instead of starting them; the shards of a multi-machine bench share them so",
    )
    ev.add_argument(
        "--shard",
        metavar="K/N",
        help="run only shard K (0-based) of N: a disjoint, deterministic share of the plan, into its own "
        "results directory; join the shards with `eval merge OUT SHARD_DIR...`",
    )
    ev.add_argument(
        "--sweep",
        choices=tuple(SWEEPS),
        help="the bench once per level into RESULTS/<level>/; llm: the oracle stand-in's LLM "
        f"profiles {', '.join(LLM_LEVELS)} (models.llm.name=<level>; each needs its thresholds "
        "file; {level} in an override becomes the level). eval report detects a sweep directory",
    )
    ev.add_argument(
        "--fresh-processes",
        action="store_true",
        help="start each episode's sim and agents as fresh interpreters instead of forking them "
        "from a pre-imported server (slower: about 1.8 s of imports per process)",
    )


def _chaos_flags(ev: argparse.ArgumentParser) -> None:
    """Fault injection (``--chaos-every``) and what it may kill."""
    ev.add_argument(
        "--chaos-every",
        type=float,
        default=0.0,
        metavar="SECONDS",
        help="fault injection: SIGKILL a random inference worker or agent every SECONDS (0: off); "
        "pair with --models.replicas=2 --supervise.agents=on-failure",
    )
    ev.add_argument("--chaos-seed", type=int, default=0, help="seed of the chaos choices")
    ev.add_argument(
        "--chaos-min-uptime",
        type=float,
        default=-1.0,
        metavar="SECONDS",
        help="a process is a chaos target once it has been up this long (default max(3 x every, 20 s))",
    )
    ev.add_argument(
        "--chaos-max-per-process",
        type=int,
        default=3,
        metavar="N",
        help="kill one process (an episode's agent, a worker) at most N times",
    )
    ev.add_argument("--chaos-targets", default="workers,agents", help="what chaos kills: workers, agents or both")
