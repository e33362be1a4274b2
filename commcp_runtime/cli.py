"""The ``commcp`` command line: one subcommand per process, plus the launcher and tools.

Every subcommand takes ``--config FILE.toml`` and dotted overrides such as
``--agent.tau2=10`` (see ``commcp_runtime.config``). Process mains live in their packages
and are imported lazily, so ``commcp --help`` stays fast and torch-free.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Callable, Sequence
from typing import Any

from commcp_runtime.config import RunConfig, load_config
from commcp_runtime.errors import CommCPError
from commcp_runtime.evaluation.sweep import LLM_LEVELS, SWEEPS
from commcp_runtime.process import setup_logging

OVERRIDE_HELP = "any config key as --section.key=value (e.g. --agent.tau2=10, --time.message_rate=2)"


def _common(parser: argparse.ArgumentParser, bus: bool = True) -> None:
    parser.add_argument("--config", metavar="FILE", help="TOML run configuration")
    parser.add_argument("--run", metavar="ID", help="run id (key prefix commcp/<run>/)")
    parser.add_argument("--seed", type=int, help="master seed of the run")
    parser.add_argument("--log-level", default="INFO", help="DEBUG, INFO, WARNING (default INFO)")
    if bus:
        parser.add_argument(
            "--connect",
            action="append",
            metavar="ENDPOINT",
            help="Zenoh endpoint to connect to, e.g. tcp/127.0.0.1:7447 (repeatable)",
        )
        parser.add_argument(
            "--listen",
            action="append",
            metavar="ENDPOINT",
            help="Zenoh endpoint to listen on (default tcp/127.0.0.1:0)",
        )
        parser.add_argument("--mode", choices=("peer", "client"), help="Zenoh session mode (default peer)")


def _add(sub: Any, name: str, help_text: str, bus: bool = True) -> argparse.ArgumentParser:
    parser: argparse.ArgumentParser = sub.add_parser(name, help=help_text, description=help_text, epilog=OVERRIDE_HELP)
    _common(parser, bus)
    return parser


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="commcp",
        description="CommCP runtime: multi-robot embodied question answering with conformally "
        "calibrated communication, as separate processes over Zenoh.",
        epilog=OVERRIDE_HELP,
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    _add(sub, "sim", "run the sim host: world, rendering, motion, clock, scoring")
    agent = _add(sub, "agent", "run one robot's agent process")
    agent.add_argument("--robot", required=True, metavar="RID", help="robot id, e.g. r0")
    _worker_parser(sub)
    router = sub.add_parser(
        "router",
        help="run a Zenoh router for multi-host deployments",
        description="run a Zenoh router for multi-host deployments",
    )
    router.add_argument(
        "--listen", action="append", metavar="ENDPOINT", help="endpoint to listen on (default tcp/127.0.0.1:7447)"
    )
    router.add_argument("--connect", action="append", metavar="ENDPOINT", help="other routers")
    router.add_argument("--log-level", default="INFO")
    _up_parser(sub)
    demo = _add(sub, "demo", "the demo episode: small procedural scene, 2 robots, CommCP with SmolLM2", bus=False)
    demo.add_argument("--rerun", nargs="+", metavar=("MODE", "TARGET"), help="off | serve | save PATH | connect URL")
    demo.add_argument("--oracle-llm", action="store_true", help="use the oracle LLM instead of SmolLM2 (fast)")
    _tool_parsers(sub)
    return parser


def _worker_parser(sub: Any) -> None:
    worker = _add(sub, "worker", "run an inference worker replica (LLM / VLM token probabilities)")
    worker.add_argument("--model", default="oracle", help="model name served (key infer/<model>/...)")
    worker.add_argument("--backend", default="oracle", help="oracle | transformers")
    worker.add_argument("--path", default="", help="model directory or GGUF file (transformers)")
    worker.add_argument("--replica", default="", help="replica id (default: host-pid)")
    worker.add_argument("--batch-window-ms", type=float, default=5.0, help="batch collection window")
    worker.add_argument("--max-batch", type=int, default=16, help="largest batch (1 turns batching off)")
    worker.add_argument(
        "--max-pending", type=int, default=256, help="queue bound; beyond it queries get an overload error"
    )


def _up_parser(sub: Any) -> None:
    up = _add(sub, "up", "start every process of one run locally and supervise them", bus=False)
    up.add_argument("--robots", type=int, help="number of robots (agent processes)")
    up.add_argument("--method", help="commcp | no-cp | com-control | no-answer-sharing | mmeuc | mmfbe")
    up.add_argument("--rerun", nargs="+", metavar=("MODE", "TARGET"), help="off | serve | save PATH | connect URL")
    up.add_argument(
        "--worker-connect",
        metavar="ENDPOINT",
        help="use inference workers already running behind this endpoint instead of starting them",
    )


def _tool_parsers(sub: Any) -> None:
    bench = _add(sub, "benchmark", "MM-EQA benchmark files: generate scenes and questions", bus=False)
    bench.add_argument("action", choices=("generate", "summary"))
    bench.add_argument(
        "--out", default="data/mmeqa", help="output directory (--seed sets the scene plan's seed, default 2024)"
    )
    bench.add_argument("--test-scenes", type=int, default=70)
    bench.add_argument("--calibration-scenes", type=int, default=20)
    cal = _add(sub, "calibrate", "conformal calibration of the relevance reasoning (thresholds file)", bus=False)
    cal.add_argument("--data", default="data/mmeqa", help="benchmark directory (calibration split)")
    cal.add_argument("--out", default="", help="thresholds file to write")
    cal.add_argument("--check", action="store_true", help="report coverage and set size on held-out scenes")
    cal.add_argument("--max-pairs", type=int, default=0, help="cap the number of calibration pairs (0: all)")
    ev = _add(sub, "bench", "evaluation: run the benchmark at scale and report", bus=False)
    ev.add_argument("action", choices=("run", "report"))
    ev.add_argument("results", nargs="?", default="results/bench")
    ev.add_argument(
        "--methods", help="comma-separated methods (default: all six; commcp,no-cp,com-control with --sweep)"
    )
    ev.add_argument("--split", default="test")
    ev.add_argument("--robots", type=int, default=2)
    ev.add_argument("--out", help="results directory (same as the positional RESULTS)")
    ev.add_argument("--seeds", type=int, help="seeds per (method, scene) (default 3; 1 with --quick)")
    ev.add_argument("--scenes", type=int, help="first N scenes of the split (default all; 3 with --quick)")
    ev.add_argument("--data", default="data/mmeqa", help="benchmark directory (generated when missing)")
    ev.add_argument("--timeout", type=float, default=300.0, help="hard per-episode wall-clock limit (s)")
    ev.add_argument("--jobs", type=int, default=2)
    ev.add_argument("--quick", action="store_true", help="3 scenes, 1 seed (smoke preset)")
    ev.add_argument(
        "--sweep",
        choices=tuple(SWEEPS),
        help="run: the bench once per level into RESULTS/<level>/; llm: the oracle stand-in's LLM "
        f"profiles {', '.join(LLM_LEVELS)} (models.llm.name=<level>; each needs its thresholds "
        "file; {level} in an override becomes the level). report detects a sweep directory",
    )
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
    ev.add_argument(
        "--fresh-processes",
        action="store_true",
        help="start each episode's sim and agents as fresh interpreters instead of forking them "
        "from a pre-imported server (slower: about 1.8 s of imports per process)",
    )


def config_from_args(args: argparse.Namespace, overrides: Sequence[str]) -> RunConfig:
    extra = list(overrides)
    for name in ("run", "seed"):
        if getattr(args, name, None) is not None:
            extra.append(f"{name}={getattr(args, name)}")
    if getattr(args, "connect", None):
        extra.append("bus.connect=" + ",".join(args.connect))
    if getattr(args, "listen", None):
        extra.append("bus.listen=" + ",".join(args.listen))
    if getattr(args, "mode", None):
        extra.append(f"bus.mode={args.mode}")
    return load_config(args.config, extra)


COMMANDS: dict[str, str] = {
    "sim": "sim_host.process:main",
    "agent": "agents.process:main",
    "worker": "inference_worker.server:main",
    "router": "commcp_runtime.router:main",
    "up": "commcp_runtime.up:main",
    "demo": "commcp_runtime.up:demo_main",
    "benchmark": "sim_host.benchmark.cli:main",
    "calibrate": "agents.calibrate:main",
    "bench": "commcp_runtime.evaluation.cli:main",
}


def _entry(command: str) -> Callable[[argparse.Namespace, list[str]], int]:
    module, _, func = COMMANDS[command].partition(":")
    fn: Callable[[argparse.Namespace, list[str]], int] = getattr(importlib.import_module(module), func)
    return fn


def _split_overrides(rest: list[str]) -> list[str]:
    """Leftover ``--a.b=v`` or ``--a.b v`` arguments as ``a.b=v`` overrides."""
    out: list[str] = []
    i = 0
    while i < len(rest):
        arg = rest[i]
        if not arg.startswith("--") or "." not in arg.split("=")[0]:
            raise CommCPError(f"unrecognised argument {arg!r} (config overrides look like --agent.tau2=10)")
        if "=" in arg:
            out.append(arg[2:])
        elif i + 1 < len(rest):
            out.append(f"{arg[2:]}={rest[i + 1]}")
            i += 1
        else:
            raise CommCPError(f"override {arg} needs a value")
        i += 1
    return out


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args, rest = parser.parse_known_args(argv)
    setup_logging(getattr(args, "log_level", "INFO"), getattr(args, "robot", "") or args.command)
    try:
        overrides = _split_overrides(rest)
        return _entry(args.command)(args, overrides)
    except CommCPError as exc:  # bad input: one line (a message never spans lines), exit code 2
        message = " ".join(str(exc).splitlines())
        sys.stderr.write(f"commcp {args.command}: error: {message}\n")
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
