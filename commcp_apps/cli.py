"""The ``commcp`` command: every process's command, plus the applications' own.

The process packages declare their commands and flags (``sim_host.cli``, ``agents.cli``,
``inference_worker.cli``); the applications' commands (the router, the ``up`` launcher,
the demo, the dataset, calibration and evaluation commands) are declared here. Every
command takes ``--config FILE.toml`` and dotted overrides such as ``--agent.tau2=10``.
``commcp benchmark`` and ``commcp bench`` are the deprecated names of ``commcp dataset``
and ``commcp eval``.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from agents.cli import COMMAND as AGENT
from commcp_apps.evaluation.sweep import LLM_LEVELS, SWEEPS
from commcp_runtime.command import Command, add_zenoh_config, run
from commcp_runtime.command import build_parser as _build
from inference_worker.cli import COMMAND as WORKER
from sim_host.cli import COMMAND as SIM

PROG = "commcp"
DESCRIPTION = (
    "CommCP runtime: multi-robot embodied question answering with conformally "
    "calibrated communication, as separate processes over Zenoh."
)


def _router_flags(router: argparse.ArgumentParser) -> None:
    router.add_argument(
        "--listen", action="append", metavar="ENDPOINT", help="endpoint to listen on (default tcp/127.0.0.1:7447)"
    )
    router.add_argument("--connect", action="append", metavar="ENDPOINT", help="other routers")
    router.add_argument(
        "--config",
        metavar="FILE",
        help="Zenoh JSON5 router configuration (TLS, auth, access control; `commcp deploy acl` writes one)",
    )
    add_zenoh_config(router)
    router.add_argument("--log-level", default="INFO")


def _deploy_flags(deploy: argparse.ArgumentParser) -> None:
    from commcp_apps.deploy.cli import add_arguments

    add_arguments(deploy)


def _up_flags(up: argparse.ArgumentParser) -> None:
    up.add_argument("--robots", type=int, help="number of robots (agent processes)")
    up.add_argument("--method", help="commcp | no-cp | com-control | no-answer-sharing | mmeuc | mmfbe")
    up.add_argument("--rerun", nargs="+", metavar=("MODE", "TARGET"), help="off | serve | save PATH | connect URL")
    up.add_argument(
        "--worker-connect",
        metavar="ENDPOINT",
        help="use inference workers already running behind this endpoint instead of starting them",
    )
    up.add_argument(
        "-v", "--verbose", action="store_true", help="every process' per-step lines (default: progress and results)"
    )


def _demo_flags(demo: argparse.ArgumentParser) -> None:
    demo.add_argument("--rerun", nargs="+", metavar=("MODE", "TARGET"), help="off | serve | save PATH | connect URL")
    demo.add_argument("--oracle-llm", action="store_true", help="use the oracle LLM instead of SmolLM2 (fast)")
    demo.add_argument(
        "-v", "--verbose", action="store_true", help="every process' per-step lines (default: progress and results)"
    )


def _dataset_flags(dataset: argparse.ArgumentParser) -> None:
    dataset.add_argument("action", choices=("generate", "summary"))
    dataset.add_argument(
        "--out", default="data/mmeqa", help="output directory (--seed sets the scene plan's seed, default 2024)"
    )
    dataset.add_argument(
        "--source",
        choices=("procedural", "mesh"),
        default="procedural",
        help="procedural households, or the mesh scenes (HM3D layout) under --scenes",
    )
    dataset.add_argument("--scenes", default="", help="with --source mesh: the folder of scene directories")
    dataset.add_argument(
        "--test-scenes", type=int, default=None, help="default 70; with --source mesh: all but the calibration scenes"
    )
    dataset.add_argument(
        "--calibration-scenes", type=int, default=None, help="default 40; with --source mesh: a fifth of the scenes"
    )
    dataset.add_argument(
        "--questions",
        type=int,
        default=None,
        metavar="N",
        help="questions per procedural scene (default 12: 2 robots x 3 with spares); a team of R robots "
        "with Q questions each needs R x Q (the first 12 are the default benchmark's)",
    )


def _calibrate_flags(cal: argparse.ArgumentParser) -> None:
    cal.add_argument("--data", default="data/mmeqa", help="benchmark directory (calibration split)")
    cal.add_argument("--out", default="", help="thresholds file to write")
    cal.add_argument(
        "--check",
        action="store_true",
        help="report the thresholds file's coverage on the pairs of --data (e.g. a benchmark of another --seed)",
    )
    cal.add_argument(
        "--split", action="store_true", help="calibrate on half of the calibration scenes, check on the other half"
    )
    cal.add_argument("--max-pairs", type=int, default=0, help="cap the number of calibration pairs (0: all)")


def _config_flags(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("action", choices=("show",), help="show: print the effective configuration as TOML")
    _up_flags(parser)  # every flag of `up`: show prints what that `up` would run with


def _eval_plan_flags(ev: argparse.ArgumentParser) -> None:
    """What to run: the action, where the results go, the methods, scenes and seeds."""
    ev.add_argument("action", choices=("run", "report", "merge"))
    ev.add_argument("results", nargs="?", default="results/bench", help="results directory (merge: the target)")
    ev.add_argument("shards", nargs="*", metavar="SHARD_DIR", help="merge: the shards' results directories")
    ev.add_argument(
        "--methods", help="comma-separated methods (default: all six; commcp,no-cp,com-control with --sweep)"
    )
    ev.add_argument("--split", default="test", help="benchmark split: test or calibration (default test)")
    ev.add_argument("--robots", type=int, default=2, help="robots per episode (default 2)")
    ev.add_argument("--out", help="results directory (same as the positional RESULTS)")
    ev.add_argument("--seeds", type=int, help="seeds per (method, scene) (default 3; 1 with --quick)")
    ev.add_argument("--scenes", type=int, help="first N scenes of the split (default all; 3 with --quick)")
    ev.add_argument("--data", default="data/mmeqa", help="benchmark directory (generated when missing)")


def _eval_run_flags(ev: argparse.ArgumentParser) -> None:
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
        help="run: the bench once per level into RESULTS/<level>/; llm: the oracle stand-in's LLM "
        f"profiles {', '.join(LLM_LEVELS)} (models.llm.name=<level>; each needs its thresholds "
        "file; {level} in an override becomes the level). report detects a sweep directory",
    )


def _eval_chaos_flags(ev: argparse.ArgumentParser) -> None:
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


def _eval_flags(ev: argparse.ArgumentParser) -> None:
    _eval_plan_flags(ev)
    _eval_run_flags(ev)
    _eval_chaos_flags(ev)
    ev.add_argument(
        "--fresh-processes",
        action="store_true",
        help="start each episode's sim and agents as fresh interpreters instead of forking them "
        "from a pre-imported server (slower: about 1.8 s of imports per process)",
    )


COMMANDS: tuple[Command, ...] = (
    SIM,
    AGENT,
    WORKER,
    Command(
        "router",
        "run a Zenoh router for multi-host deployments",
        "commcp_apps.router:main",
        _router_flags,
        common=False,
    ),
    Command(
        "deploy",
        "the secure profile (certificates, access control) and multi-host runs from a site manifest",
        "commcp_apps.deploy.cli:main",
        _deploy_flags,
        common=False,
    ),
    Command(
        "up", "start every process of one run locally and supervise them", "commcp_apps.up:main", _up_flags, bus=False
    ),
    Command(
        "config",
        "print the effective configuration (defaults, --config FILE, overrides) as TOML",
        "commcp_apps.config_show:main",
        _config_flags,
    ),
    Command(
        "demo",
        "the demo episode: small procedural scene, 2 robots, CommCP with SmolLM2",
        "commcp_apps.up:demo_main",
        _demo_flags,
        bus=False,
    ),
    Command(
        "dataset",
        "MM-EQA benchmark files: generate scenes and questions",
        "commcp_apps.dataset:main",
        _dataset_flags,
        bus=False,
        aliases=("benchmark",),
    ),
    Command(
        "calibrate",
        "conformal calibration of the relevance reasoning (thresholds file)",
        "commcp_apps.calibrate:main",
        _calibrate_flags,
        bus=False,
    ),
    Command(
        "eval",
        "evaluation: run the benchmark at scale and report",
        "commcp_apps.evaluation.cli:main",
        _eval_flags,
        bus=False,
        aliases=("bench",),
    ),
)


def build_parser() -> argparse.ArgumentParser:
    return _build(COMMANDS, PROG, DESCRIPTION)


def main(argv: Sequence[str] | None = None) -> int:
    return run(COMMANDS, argv, PROG, DESCRIPTION)


if __name__ == "__main__":
    sys.exit(main())
