"""``commcp eval run``: every planned episode as its own run against shared workers.

Episodes run ``jobs`` at a time; each starts only its sim host and agents (their argv
connect to the shared worker endpoint; they are forked from a pre-imported server, see
:mod:`commcp_apps.evaluation.prefork`, unless ``--fresh-processes``), writes its children's output to
``logs/<run>.log`` and its result JSON to ``episodes/<run>.json``, and appends one record
to ``episodes.jsonl``. Finished episodes are skipped on the next invocation; failed ones
are recorded and retried. A hard per-episode timeout kills the episode's process groups.
Ctrl-C (or SIGTERM) stops every child and records nothing for the interrupted episodes.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import itertools
import json
import signal
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

from commcp_apps.evaluation.chaos import ChaosMonkey
from commcp_apps.evaluation.plan import Episode
from commcp_apps.evaluation.prefork import Prefork
from commcp_apps.evaluation.progress import Progress
from commcp_apps.evaluation.records import OK, RECORDS_FILE, EpisodeRecord, RecordFile, make_record
from commcp_apps.evaluation.workers import ExternalWorkers, SharedWorkers, shared_models
from commcp_apps.launcher import RestartPolicy, ServedModel, Supervisor, local_hub, socket_dir
from commcp_runtime.errors import CommCPError
from commcp_runtime.files import close_log, disk_errors, log_error

_HUBS = itertools.count()


@dataclass(frozen=True)
class BenchOptions:
    results_dir: Path
    jobs: int
    timeout_s: float
    prefork: Prefork | None = None  # None: every episode process is a fresh interpreter
    sockets: Path = Path("/tmp")  # where episode hubs (Unix sockets) live; set by run_bench
    chaos: ChaosMonkey | None = None  # fault injection (--chaos-every)
    worker_endpoints: tuple[str, ...] = ()  # --worker-connect: use these, start none


async def run_episode(
    ep: Episode, opts: BenchOptions, worker_endpoints: tuple[str, ...], cleanup: set[asyncio.Task[None]]
) -> EpisodeRecord:
    """One episode; once its result file is written the lane moves on while ``cleanup`` stops it."""
    from commcp_apps.up import process_specs

    out_json, log_path = _episode_paths(ep, opts.results_dir)
    cfg = ep.config(out_json)
    start = time.monotonic()
    with disk_errors(log_path):
        log = log_path.open("w", encoding="utf-8")
    hub = local_hub(opts.sockets, f"e{next(_HUBS)}")  # bound by the episode's sim host itself
    group = Supervisor.logging_to(process_specs(cfg, hub, worker_endpoints), log, opts.prefork)
    error = await _run_until_result(ep, opts, group, log, out_json)
    result = _result(out_json)
    if not error and result is None:
        error = f"the sim wrote no result file {out_json.name}"
    await _wind_down(group, log, error, cleanup)
    if (disk := log_error(log)) is not None:
        raise disk  # the disk is full: the bench stops here, one line, exit 2
    code = opts.prefork.code if opts.prefork is not None else None
    record = await asyncio.to_thread(
        make_record, cfg, result if not error else None, error, time.monotonic() - start, code
    )
    return dataclasses.replace(
        record,
        restarts=group.restarts(),  # processes of this episode restarted by their policy
        chaos_kills=opts.chaos.kills_of(ep.run_id) if opts.chaos is not None else None,
    )


async def _run_until_result(ep: Episode, opts: BenchOptions, group: Supervisor, log: TextIO, out_json: Path) -> str:
    """Start the episode's processes and wait for its result: "" or the failure. The processes
    are stopped here only when the wait itself is interrupted (Ctrl-C, a lane cancelled)."""
    try:
        await group.start()
        if opts.chaos is not None:
            opts.chaos.track(ep.run_id, group)
        return await asyncio.wait_for(_until_result(group, out_json), opts.timeout_s)
    except TimeoutError:
        return f"timed out after {opts.timeout_s:.0f} s (process groups killed)"
    except BaseException:
        await _stop_and_close(group, log)
        raise
    finally:
        if opts.chaos is not None:
            opts.chaos.untrack(ep.run_id)


async def _wind_down(group: Supervisor, log: TextIO, error: str, cleanup: set[asyncio.Task[None]]) -> None:
    """A failed episode's processes write their stacks into the log and are stopped; a
    finished one's are stopped in the background (a task in ``cleanup``)."""
    if error:
        await group.dump_state()  # where the survivors waited, for the log
        await _stop_and_close(group, log)
    else:
        task = asyncio.create_task(_stop_and_close(group, log))
        cleanup.add(task)
        task.add_done_callback(cleanup.discard)


def _episode_paths(ep: Episode, results_dir: Path) -> tuple[Path, Path]:
    """The episode's result file (removed: a stale one must not count) and its log file."""
    out_json = results_dir / "episodes" / f"{ep.run_id}.json"
    log_path = results_dir / "logs" / f"{ep.run_id}.log"
    with disk_errors(out_json.parent):
        for path in (out_json, log_path):
            path.parent.mkdir(parents=True, exist_ok=True)
        out_json.unlink(missing_ok=True)
    return out_json, log_path


async def _stop_and_close(group: Supervisor, log: TextIO) -> None:
    try:
        await group.stop()
    finally:
        close_log(log)


async def _until_result(group: Supervisor, out_json: Path) -> str:
    """ "" once the result file holds a result (or the sim ended cleanly); else the failure."""
    watch = asyncio.create_task(group.watch())
    try:
        while not watch.done():
            if _result(out_json) is not None:
                return ""
            await asyncio.wait([watch], timeout=0.25)
        return watch.result()
    finally:
        watch.cancel()


def _result(path: Path) -> dict[str, Any] | None:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError):
        return None
    return data if isinstance(data, dict) else None


@dataclass
class Scheduler:
    todo: deque[Episode]
    opts: BenchOptions
    records: RecordFile
    progress: Progress
    workers: SharedWorkers | ExternalWorkers
    cleanup: set[asyncio.Task[None]] = field(default_factory=set)

    async def lane(self) -> None:
        while self.todo:
            if self.workers.failed():
                raise CommCPError(f"shared inference worker died: {self.workers.failed()}")
            ep = self.todo.popleft()
            self.progress.running += 1
            try:
                record = await run_episode(ep, self.opts, self.workers.endpoints, self.cleanup)
            finally:
                self.progress.running -= 1
            self.records.append(record)
            if record.status == OK:
                self.progress.done += 1
            else:
                self.progress.failed += 1
                self.progress.stream.write(f"\n[bench] {ep.run_id} failed: {record.error}\n")
            self.progress.show()

    async def ticker(self) -> None:
        while True:
            self.progress.show()
            await asyncio.sleep(1.0)


async def run_bench(plan: list[Episode], opts: BenchOptions, replicas: int) -> int:
    records = RecordFile(opts.results_dir / RECORDS_FILE)
    finished = records.done()
    todo = deque(ep for ep in plan if ep.run_id not in finished)
    progress = Progress(total=len(plan), done=len(plan) - len(todo))
    if not todo:
        progress.close()
        return 0
    from commcp_apps.up import restart_policy

    configs = [ep.config(Path("unused.json")) for ep in _one_per_method(todo)]
    models, first = shared_models(configs), configs[0]
    if opts.prefork is not None:
        opts.prefork.start()  # before the workers: nothing else starts while it sets its environment
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for signum in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(signum, stop.set)
    try:
        with socket_dir() as sockets:
            policy = restart_policy(first, first.supervise.workers)
            async with _worker_pool(opts, models, replicas, sockets, policy) as workers:
                sched = Scheduler(todo, dataclasses.replace(opts, sockets=sockets), records, progress, workers)
                if opts.chaos is not None:
                    opts.chaos.workers = workers.group
                interrupted = await _until_done_or_stopped(sched, min(opts.jobs, len(todo)), stop)
    finally:
        for signum in (signal.SIGINT, signal.SIGTERM):
            loop.remove_signal_handler(signum)
        progress.close()
        if opts.chaos is not None:
            progress.stream.write(opts.chaos.summary() + "\n")
    if interrupted:
        progress.stream.write("[bench] interrupted; every process stopped, unfinished episodes not recorded\n")
        return 130
    return 1 if progress.failed else 0


def _worker_pool(
    opts: BenchOptions, models: list[ServedModel], replicas: int, sockets: Path, policy: RestartPolicy
) -> SharedWorkers | ExternalWorkers:
    """The workers this bench starts, or (``--worker-connect``) the ones it is given."""
    if opts.worker_endpoints:
        return ExternalWorkers(opts.worker_endpoints)
    return SharedWorkers(models, replicas, opts.results_dir / "logs" / "workers.log", sockets, policy)


async def _until_done_or_stopped(sched: Scheduler, jobs: int, stop: asyncio.Event) -> bool:
    lanes = [asyncio.create_task(sched.lane()) for _ in range(jobs)]
    ticker = asyncio.create_task(sched.ticker() if sched.opts.chaos is None else _tick_and_strike(sched))
    stopper = asyncio.create_task(stop.wait())
    all_lanes: asyncio.Future[list[None]] = asyncio.gather(*lanes)
    try:
        waits: list[asyncio.Future[Any]] = [all_lanes, stopper]
        done, _ = await asyncio.wait(waits, return_when=asyncio.FIRST_COMPLETED)
        if all_lanes in done:
            all_lanes.result()  # re-raise a lane's error
        return stop.is_set()
    finally:
        for task in (*lanes, ticker, stopper):
            task.cancel()
        for task in (*lanes, ticker, stopper):
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await task
        with contextlib.suppress(asyncio.CancelledError, Exception):
            await all_lanes  # retrieved, so asyncio does not log it as never retrieved
        await asyncio.gather(*list(sched.cleanup), return_exceptions=True)


async def _tick_and_strike(sched: Scheduler) -> None:
    assert sched.opts.chaos is not None
    await asyncio.gather(sched.ticker(), sched.opts.chaos.run())


def _one_per_method(todo: deque[Episode]) -> list[Episode]:
    seen: dict[str, Episode] = {}
    for ep in todo:
        seen.setdefault(ep.method, ep)
    return list(seen.values())
