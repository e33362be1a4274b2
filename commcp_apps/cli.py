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
from commcp_apps.evaluation.flags import add_eval_arguments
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


def _models_flags(parser: argparse.ArgumentParser) -> None:
    from commcp_apps.models import add_arguments

    add_arguments(parser)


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
        "models",
        "model files: convert the shipped GGUF into a model directory for the vLLM backend",
        "commcp_apps.models:main",
        _models_flags,
        common=False,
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
        add_eval_arguments,
        common=False,  # each subcommand takes its own (`eval run --help` lists the configuration keys)
        aliases=("bench",),
    ),
)


def build_parser() -> argparse.ArgumentParser:
    return _build(COMMANDS, PROG, DESCRIPTION)


def main(argv: Sequence[str] | None = None) -> int:
    return run(COMMANDS, argv, PROG, DESCRIPTION)


if __name__ == "__main__":
    sys.exit(main())
