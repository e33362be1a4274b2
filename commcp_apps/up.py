"""``commcp up`` and ``commcp demo``: one run's processes, started and supervised locally."""

from __future__ import annotations

import argparse
import asyncio
import os
import sys

from commcp_apps.launcher import (
    ProcSpec,
    RestartPolicy,
    ServedModel,
    launch,
    local_hub,
    local_peer,
    module_argv,
    socket_dir,
    worker_argv,
)
from commcp_runtime import keys
from commcp_runtime.config import RunConfig, to_overrides
from commcp_runtime.config.sections import RestartMode
from commcp_runtime.config.variants import ModelRole
from commcp_runtime.errors import CommCPError

# Agents and the sim are many small numpy processes on few cores: one BLAS thread each.
SMALL_PROCESS_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def rerun_overrides(values: list[str] | None) -> list[str]:
    if not values:
        return []
    mode, *rest = values
    out = [f"rerun.mode={mode}"]
    if rest:
        out.append(f"rerun.target={rest[0]}")
    return out


def worker_models(cfg: RunConfig) -> list[ServedModel]:
    """One worker per distinct (name, backend) among the model roles the method needs."""
    from agents.methods import method

    roles: list[ModelRole] = ["vlm", "llm"] if method(cfg.agent.method).communicate else ["vlm"]
    seen: dict[tuple[str, str], ServedModel] = {}
    for role in roles:
        served = ServedModel(cfg, role)
        key = (served.model.name, served.model.backend)
        if key in seen and seen[key].model.path != served.model.path:
            raise CommCPError(f"model {served.model.name!r} is configured with two paths")
        seen.setdefault(key, served)
    return list(seen.values())


def restart_policy(cfg: RunConfig, mode: RestartMode) -> RestartPolicy:
    sup = cfg.supervise
    return RestartPolicy(mode=mode, max_restarts=sup.max_restarts, backoff_s=sup.backoff_s)


# Children of one launcher start together and the hub's sim host loads its world before it
# listens: they wait this long for it (a user's own --connect keeps bus.connect_timeout_s).
LOCAL_CONNECT_TIMEOUT_S = 120.0


# A quiet run (``commcp up`` without -v): agents log their progress and stop lines only, no
# per-step lines, and model loaders draw no progress bars.
QUIET_AGENT = ("--log-level=WARNING",)
QUIET_ENV = {"TQDM_DISABLE": "1", "HF_HUB_DISABLE_PROGRESS_BARS": "1", "TRANSFORMERS_VERBOSITY": "error"}


def process_specs(
    cfg: RunConfig, hub: str, worker_endpoints: tuple[str, ...] = (), quiet: bool = False
) -> list[ProcSpec]:
    """The run's processes: the sim listens on ``hub``; workers (unless ``worker_endpoints``
    lead to running ones) and agents connect to it (``quiet``: see ``QUIET_AGENT``). Each of
    them listens on a Unix socket of its own beside ``hub`` (:func:`local_peer`) and on no
    TCP port: Zenoh's peers reach each other directly, through the sockets gossip names."""
    zenoh = [f"bus.zenoh_config={cfg.bus.zenoh_config}"] if cfg.bus.zenoh_config else []
    base = [o for o in to_overrides(cfg) if not o.startswith("bus.")] + zenoh
    endpoints = [*worker_endpoints, hub]
    wait = f"--bus.connect_timeout_s={max(cfg.bus.connect_timeout_s, LOCAL_CONNECT_TIMEOUT_S):g}"
    peer = [f"--{o}" for o in base] + [arg for e in endpoints for arg in ("--connect", e)] + [wait]
    specs = [
        ProcSpec(
            "sim",
            module_argv("commcp_apps", "sim", *[f"--{o}" for o in base], "--listen", hub),
            primary=True,
            env=SMALL_PROCESS_ENV,
        )
    ]
    if not worker_endpoints:
        specs += worker_specs(cfg, hub, wait, QUIET_ENV if quiet else {})
    return specs + [agent_spec(cfg, f"r{i}", hub, peer, quiet) for i in range(cfg.robots.count)]


def agent_spec(cfg: RunConfig, rid: str, hub: str, peer: list[str], quiet: bool) -> ProcSpec:
    """Robot ``rid``'s agent: ``peer`` (its overrides and connect flags), listening beside ``hub``."""
    listen = ("--listen", local_peer(hub, rid))
    argv = module_argv("commcp_apps", "agent", "--robot", rid, *peer, *listen, *(QUIET_AGENT if quiet else ()))
    return ProcSpec(rid, argv, env=SMALL_PROCESS_ENV, restart=restart_policy(cfg, cfg.supervise.agents))


def worker_specs(cfg: RunConfig, hub: str, wait: str, env: dict[str, str] | None = None) -> list[ProcSpec]:
    """The run's own inference workers: ``models.replicas`` per model its method needs,
    connecting to ``hub`` and listening beside it (``wait``: their connect-timeout flag)."""
    specs: list[ProcSpec] = []
    for served in worker_models(cfg):
        for i in range(cfg.models.replicas):
            name = f"worker-{keys.model_chunk(served.model.name)}" + (f"-{i}" if cfg.models.replicas > 1 else "")
            zenoh = ("--zenoh-config", cfg.bus.zenoh_config) if cfg.bus.zenoh_config else ()
            listen = ("--listen", local_peer(hub, f"w{len(specs)}"))  # model names may be long: w0, w1, ...
            argv = worker_argv(served, f"{cfg.run}-{i}", "--connect", hub, *listen, wait, *zenoh)
            specs.append(ProcSpec(name, argv, restart=restart_policy(cfg, cfg.supervise.workers), env=dict(env or {})))
    return specs


def up_config(args: argparse.Namespace, overrides: list[str]) -> RunConfig:
    from commcp_runtime.command import config_from_args

    extra = list(overrides)
    if getattr(args, "robots", None) is not None:
        config_from_args(args, extra)  # a robots.count the file or an override gives is checked too
        extra.append(f"robots.count={args.robots}")
    if getattr(args, "method", None):
        extra.append(f"agent.method={args.method}")
    extra += rerun_overrides(getattr(args, "rerun", None))
    return config_from_args(args, extra)


def main(args: argparse.Namespace, overrides: list[str]) -> int:
    cfg = up_config(args, overrides)
    return run_up(cfg, getattr(args, "worker_connect", None), verbose=getattr(args, "verbose", False))


def run_up(cfg: RunConfig, worker_endpoint: str | None = None, verbose: bool = True) -> int:
    from commcp_apps.preflight import check_run_inputs
    from commcp_apps.viz import launch as viz_launch

    check_run_inputs(cfg)  # a bad scene, questions or thresholds file: one line, exit 2, nothing started
    run_cfg, viewers = viz_launch.prepare(cfg)  # rerun: serve adds the viewer, save clears old parts
    with socket_dir() as sockets:
        hub = local_hub(sockets)
        specs = viewers + process_specs(run_cfg, hub, (worker_endpoint,) if worker_endpoint else (), quiet=not verbose)
        names = ", ".join(s.name for s in specs)
        llm, vlm = cfg.models.llm, cfg.models.vlm
        print(
            f"[up] run {cfg.run}: {cfg.robots.count} robots, method {cfg.agent.method}, "
            f"llm {llm.backend}:{llm.name}, vlm {vlm.backend}:{vlm.name}; processes {names}; bus {hub}; "
            f"restarts: workers {cfg.supervise.workers}, agents {cfg.supervise.agents}",
            flush=True,
        )
        code = asyncio.run(launch(specs))
    viz_launch.finish(run_cfg)  # rerun save: merge the processes' parts into one file
    return code


DEMO_DEFAULTS = [
    "run=demo",
    "scene.size=small",
    "scene.seed=3",
    "robots.count=2",
    "agent.method=commcp",
    "models.llm.name=smollm2",
    "models.llm.backend=transformers",
    "models.vlm.name=oracle",
    "models.vlm.backend=oracle",
    "agent.log_decisions=false",
    "agent.skip_analysis=true",
]


# What the shipped LLM's relevance judgments are worth, measured (docs/standin/smollm2-pairs.md:
# `python bench/bench_llm_pairs.py --pairs 200`, the demo's one-stage prompt).
SMOLLM2_PAIRS = (
    "SmolLM2-135M's relevance judgments are worth little: on 200 calibration pairs it answers "
    '"A: the same object" to every pair, accuracy 0.285, no better than always saying A '
    "(docs/standin/smollm2-pairs.md), so its calibrated thresholds let nearly every object into a message "
    'and most objects a message offers as "may be your target" are not. For judgments worth reading, '
    "pass --oracle-llm (the simulated LLM), or run a larger model on a GPU host (its worker picks CUDA by "
    "itself): calibrate it once, `commcp calibrate --models.llm.name=NAME --models.llm.backend=transformers "
    "--models.llm.path=MODEL_DIR`, then `commcp demo --models.llm.name=NAME --models.llm.path=MODEL_DIR "
    '--models.llm.dtype=bfloat16` (docs/vlm.md, "A real model on a GPU host").'
)


def demo_banner(cfg: RunConfig) -> str:
    text = (
        "[demo] CommCP on a small procedural household with 2 robots. Relevance reasoning (messages) "
        f"uses the LLM {cfg.models.llm.backend}:{cfg.models.llm.name}; the VLM role (answers, view "
        "relevance, semantic values) is the ORACLE backend, a simulated VLM driven by the sim's ground "
        "truth, because no VLM weights ship offline. To finish in minutes on a CPU the relevance "
        "reasoning is one-stage (agent.skip_analysis=true, a documented deviation from the paper's "
        "analysis-then-letter prompts; pass --agent.skip_analysis=false for the paper's two stages)."
    )
    if cfg.models.llm.name == "smollm2" and cfg.models.llm.backend == "transformers" and not cfg.models.llm.path:
        text += "\n[demo] " + SMOLLM2_PAIRS
    return text


def demo_defaults(overrides: list[str]) -> list[str]:
    """The demo's defaults under ``overrides``: without its scene size when another scene
    source is chosen (``scene.size`` is a key of the procedural source only)."""
    sources = [o.lstrip("-").partition("=")[2] for o in overrides if o.lstrip("-").startswith("scene.source=")]
    if sources and sources[-1] != "procedural":
        return [d for d in DEMO_DEFAULTS if not d.startswith("scene.size=")]
    return list(DEMO_DEFAULTS)


def demo_main(args: argparse.Namespace, overrides: list[str]) -> int:
    defaults = demo_defaults(overrides)
    if getattr(args, "oracle_llm", False):
        defaults += ["models.llm.name=oracle", "models.llm.backend=oracle"]
    cfg = up_config(args, defaults + list(overrides))
    print(demo_banner(cfg), flush=True)
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    sys.stdout.flush()
    return run_up(cfg, verbose=getattr(args, "verbose", False))
