"""``commcp calibrate``: conformal thresholds for the relevance reasoning (paper §IV-B).

Runs the agents' own two-stage relevance reasoning (:class:`RelevanceJudge`, through an
inference worker) over the calibration pairs of the calibration scenes, then takes the
split-conformal thresholds of the true-option probabilities (tempered to
``agent.llm_temperature``, as the agents see them): one set for pairs whose
true option is A (same object), one for B (highly relevant), each at its own miscoverage
(``conformal.eps1_a``, ``conformal.eps1_b``). True options come from the household
taxonomy and the scene geometry (sim_host.benchmark.calibration).

``--check`` judges the pairs of ``--data`` and reports the configured thresholds file's
coverage on them, per option against its target (1 - eps1 of that option), with a
scene-clustered bootstrap interval, and the mean prediction-set size: run it on a
benchmark made with another generator seed to see the coverage on unseen scenes.
``--split`` calibrates on half of the calibration scenes and checks on the other half.

Without ``--bus.connect`` a worker for the configured LLM is started as a child process
(listening on a Unix socket in a private directory) and stopped at the end. The
calibrating process itself listens on nothing unless ``bus.listen`` is set.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import hashlib
import logging
import os
import signal
import sys
import time
from pathlib import Path

from agents.communication import Judgment, PartnerRequest, RelevanceJudge
from agents.conformal import Thresholds, calibrate
from agents.threshold_files import thresholds_path, warn_mismatch
from commcp_apps.calibration_check import Labelled, check, mean_set_size
from commcp_apps.launcher import ServedModel, local_hub, socket_dir, worker_argv
from commcp_apps.orphans import child_hook
from commcp_runtime.bus import Bus, BusConfig
from commcp_runtime.config import RunConfig
from commcp_runtime.config.bus import DEFAULT_LISTEN
from commcp_runtime.errors import CommCPError
from commcp_runtime.inference import InferenceClient
from commcp_runtime.process import run_async
from commcp_runtime.schema import ObjectInfo
from sim_host.benchmark.calibration import CalibrationPair, load_pairs

log = logging.getLogger("calibrate")


def pair_object(i: int, pair: CalibrationPair) -> ObjectInfo:
    return ObjectInfo(
        instance_id=i + 1,
        category=pair.observed_category,
        colour=pair.observed_colour,
        position=(0.0, 0.0, 0.0),
        room=pair.observed_room,
        state="",
        pixels=100,
    )


async def judge_pairs(judge: RelevanceJudge, pairs: list[CalibrationPair], jobs: int = 4) -> list[Judgment]:
    """Judge every pair (several in flight, so a batching worker can batch), with progress."""
    sem = asyncio.Semaphore(jobs)
    done = 0
    start = last = time.perf_counter()

    async def one(i: int, pair: CalibrationPair) -> Judgment:
        nonlocal done, last
        async with sem:
            # The request names the pair's scene, so the LLM's sampled analysis (its seed
            # follows the qid) differs between pair sets of other generator seeds.
            req = PartnerRequest("partner", f"cal-{pair.scene_id}-{i}", "", (pair.target_category,))
            j = await judge.judge(pair_object(i, pair), req, 0.0)
        done += 1
        now = time.perf_counter()
        if now - last >= 2.0 or done == len(pairs):
            last = now
            rate = done / max(now - start, 1e-9)
            sys.stderr.write(
                f"[calibrate] {done}/{len(pairs)} pairs, {rate:.2f}/s, ETA {(len(pairs) - done) / rate:.0f} s\n"
            )
        return j

    return list(await asyncio.gather(*(one(i, p) for i, p in enumerate(pairs))))


def true_probs(pairs: list[CalibrationPair], judged: list[Judgment], option: str) -> list[float]:
    return [j.p(option) for p, j in zip(pairs, judged, strict=True) if p.option == option]


def pairs_digest(pairs: list[CalibrationPair]) -> str:
    text = "\n".join(f"{p.scene_id}|{p.observed_category}|{p.target_category}|{p.option}" for p in pairs)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def split_by_scene(pairs: list[CalibrationPair]) -> tuple[list[CalibrationPair], list[CalibrationPair]]:
    scenes = sorted({p.scene_id for p in pairs})
    held = set(scenes[1::2])
    return [p for p in pairs if p.scene_id not in held], [p for p in pairs if p.scene_id in held]


def cap(pairs: list[CalibrationPair], max_pairs: int) -> list[CalibrationPair]:
    """An even subsample across the file (pairs are grouped by scene)."""
    if max_pairs <= 0 or len(pairs) <= max_pairs:
        return pairs
    step = len(pairs) / max_pairs
    return [pairs[int(i * step)] for i in range(max_pairs)]


def report(th: Thresholds) -> str:
    return (
        f"model {th.model} ({th.backend}): threshold A {th.a:.4f} (eps1_a {th.eps1_a}, n={th.n_a}), "
        f"threshold B {th.b:.4f} (eps1_b {th.eps1_b}, n={th.n_b}), temperature {th.temperature:g}"
    )


def print_check(th: Thresholds, pairs: list[CalibrationPair], judged: list[Judgment], seed: int) -> None:
    """Each option's coverage against its own target (1 - eps1 of the option), with a
    scene-clustered bootstrap interval, and the mean prediction-set size."""
    rows = [Labelled(p.scene_id, p.option, j.probabilities) for p, j in zip(pairs, judged, strict=True)]
    for line in check(th, rows, seed):
        print(line.line())
    print(f"mean prediction-set size {mean_set_size(th, rows):.2f} over {len(rows)} pairs")


async def check_thresholds(cfg: RunConfig, judge: RelevanceJudge, pairs: list[CalibrationPair]) -> int:
    """The configured thresholds file's coverage on these pairs (fitted elsewhere)."""
    path = thresholds_path(cfg)
    if not path.exists():
        raise CommCPError(f"no thresholds file {path} to check; make one with `commcp calibrate` first")
    th = Thresholds.load(path)
    warn_mismatch(path, th, cfg)
    print(f"checking {path.name}: {report(th)}")
    if pairs_digest(pairs) == th.pairs_hash:
        log.warning("these are the pairs %s was fitted on: the coverage below is in-sample", path.name)
    log.info("judging %d pairs with %s", len(pairs), cfg.models.llm.name)
    print_check(th, pairs, await judge_pairs(judge, pairs), cfg.seed)
    return 0


async def run_calibration(cfg: RunConfig, args: argparse.Namespace, judge: RelevanceJudge) -> int:
    pairs = cap(load_pairs(Path(args.data) / "calibration" / "pairs.json"), args.max_pairs)
    used = [p for p in pairs if p.option in ("A", "B")]  # only true-A and true-B scores calibrate
    if args.check and not args.split:
        return await check_thresholds(cfg, judge, used)
    cal, held = split_by_scene(used) if args.split else (used, [])
    log.info(
        "judging %d calibration pairs%s with %s",
        len(cal) + len(held),
        f" ({len(cal)} to calibrate, {len(held)} held out)" if held else "",
        cfg.models.llm.name,
    )
    judged = await judge_pairs(judge, cal + held)
    cal_j, held_j = judged[: len(cal)], judged[len(cal) :]
    command = "commcp calibrate " + " ".join(sys.argv[2:]) if len(sys.argv) > 2 else "commcp calibrate"
    th = calibrate(
        true_probs(cal, cal_j, "A"),
        true_probs(cal, cal_j, "B"),
        cfg.conformal.eps1_a,
        cfg.conformal.eps1_b,
        cfg.models.llm.name,
        cfg.models.llm.backend,
        command,
        pairs_digest(cal),
        cfg.agent.llm_temperature,
    )
    print(report(th))
    if args.split:
        print("held-out scenes:")
        print_check(th, held, held_j, cfg.seed)
        return 0
    out = Path(args.out) if args.out else thresholds_path(cfg)
    th.save(out)
    print(f"wrote {out}")
    return 0


@contextlib.asynccontextmanager
async def worker_for(cfg: RunConfig):  # type: ignore[no-untyped-def]
    """Start a worker for the LLM listening on a Unix socket of its own; yield the endpoint; stop it."""
    with socket_dir() as sockets:
        endpoint = local_hub(sockets, "calibrate")
        argv = worker_argv(ServedModel(cfg, "llm"), "calibrate", "--listen", endpoint)
        proc = await asyncio.create_subprocess_exec(*argv, start_new_session=True, preexec_fn=child_hook())
        try:
            yield endpoint
        finally:
            await _stop_worker(proc)


async def _stop_worker(proc: asyncio.subprocess.Process) -> None:
    if proc.returncode is not None:
        return
    with contextlib.suppress(ProcessLookupError):
        os.killpg(proc.pid, signal.SIGINT)
    try:
        await asyncio.wait_for(proc.wait(), 10)
    except TimeoutError:
        os.killpg(proc.pid, signal.SIGKILL)


def calibrate_bus(cfg: RunConfig, connect: tuple[str, ...], timeout_s: float) -> BusConfig:
    """The calibrating process' session: it only asks the workers at ``connect`` (or those
    gossip names), so it listens on nothing unless ``bus.listen`` says where."""
    listen = cfg.bus.listen if cfg.bus.listen != DEFAULT_LISTEN else ()
    return BusConfig(listen=listen, connect=connect, connect_timeout_s=timeout_s)


async def calibrate_main(cfg: RunConfig, args: argparse.Namespace) -> int:
    if not (Path(args.data) / "calibration" / "pairs.json").exists():
        raise CommCPError(f"no calibration pairs under {args.data}; run `commcp dataset generate --out {args.data}`")
    async with contextlib.AsyncExitStack() as stack:
        connect = cfg.bus.connect or (await stack.enter_async_context(worker_for(cfg)),)
        # A worker started here listens only once its model is loaded: no connect limit
        # then (wait_ready below bounds the wait); an endpoint given with --bus.connect has one.
        timeout = cfg.bus.connect_timeout_s if cfg.bus.connect else 0.0
        bus = await stack.enter_async_context(await Bus.open(calibrate_bus(cfg, tuple(connect), timeout)))
        llm = InferenceClient(bus, cfg.models.llm.name, cfg.run, "calibrate", cfg.models.llm.timeout_s)
        await llm.wait_ready(timeout=180)
        # The agents' own judge (analysis, prompt order, temperature): the thresholds are
        # taken on the tempered probabilities the filter will see.
        judge = RelevanceJudge.for_agent(llm, cfg.seed, cfg.agent, judge_once=False)
        return await run_calibration(cfg, args, judge)
    return 1


def main(args: argparse.Namespace, overrides: list[str]) -> int:
    from commcp_runtime.command import config_from_args

    cfg = config_from_args(args, overrides)
    return run_async(lambda: calibrate_main(cfg, args))
