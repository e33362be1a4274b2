"""Fault injection: the chaos monkey, and a bench that survives it (issue: faults).

The slow test runs 12 episodes twice: undisturbed, 6 at once (every episode binds its own
hub: no port races), then with 2 worker replicas, agents restarted on failure and a random
worker or agent SIGKILLed every few seconds. No episode may fail; killed agents show as
restarted; an episode whose agents were never killed must equal its undisturbed twin
(worker kills included: queries go to the other replica or wait for the restarted one).
"""

from __future__ import annotations

import asyncio
import json
import sys
from pathlib import Path
from typing import Any

import pytest

from commcp_apps.evaluation.chaos import ChaosMonkey, parse_targets
from commcp_apps.evaluation.records import ChaosKill
from commcp_apps.launcher import ProcSpec, Supervisor
from commcp_runtime.errors import CommCPError
from tests.conftest import Children

from .test_bench import bench

SLEEPER = [sys.executable, "-c", "import time; time.sleep(60)"]


def test_targets_are_checked() -> None:
    assert parse_targets("agents") == ("agents",)
    with pytest.raises(CommCPError, match="subset of workers, agents"):
        parse_targets("sim")
    with pytest.raises(CommCPError, match="> 0"):
        ChaosMonkey(0, 0, ("agents",), Path("x"))


def test_strike_kills_only_live_targets_and_logs_each_kill(tmp_path: Path) -> None:
    async def main() -> tuple[ChaosMonkey, list[Supervisor]]:
        workers = Supervisor([ProcSpec("worker-0", SLEEPER)], lambda n, line: None)
        episode = Supervisor(
            [ProcSpec("sim", SLEEPER, primary=True), ProcSpec("r0", SLEEPER), ProcSpec("r1", SLEEPER)],
            lambda n, line: None,
        )
        monkey = ChaosMonkey(1.0, seed=7, targets=("agents",), log_path=tmp_path / "chaos.jsonl", min_uptime_s=0.5)
        monkey.workers = workers
        try:
            await workers.start()
            await episode.start()
            monkey.track("ep", episode)
            assert monkey.candidates() == []  # nothing has been up for 0.5 s yet
            await asyncio.sleep(0.6)
            names = sorted(c.spec.name for _, c in monkey.candidates())
            assert names == ["r0", "r1"]  # never the sim, never a worker when only agents are targets
            monkey.kills.append(ChaosKill(0.0, "ep", "r0", 0))  # as if r0 had been hit before
            monkey.max_per_process = 1
            assert [c.spec.name for _, c in monkey.candidates()] == ["r1"]
            monkey.kills.clear()
            monkey.max_per_process = 3
            first = monkey.strike()
            second = monkey.strike()
            assert first and second and {first.process, second.process} == {"r0", "r1"}
            for _ in range(100):
                if not monkey.candidates():
                    break
                await asyncio.sleep(0.05)
            assert monkey.strike() is None  # both dead, nothing restarts them
        finally:
            await workers.stop()
            await episode.stop()
        return monkey, [workers, episode]

    monkey, _ = asyncio.run(main())
    assert sorted(monkey.kills_of("ep")) == ["r0", "r1"]
    logged = [json.loads(line) for line in (tmp_path / "chaos.jsonl").read_text().splitlines()]
    assert [k["process"] for k in logged] == [k.process for k in monkey.kills]


def test_an_episode_being_stopped_is_not_struck(tmp_path: Path) -> None:
    """Its result is decided; a kill then tests nothing and its supervisor would not report it."""

    async def main() -> tuple[int, int, bool]:
        episode = Supervisor([ProcSpec("sim", SLEEPER, primary=True), ProcSpec("r0", SLEEPER)], lambda n, line: None)
        monkey = ChaosMonkey(1.0, seed=7, targets=("agents",), log_path=tmp_path / "chaos.jsonl", min_uptime_s=0.0)
        try:
            await episode.start()
            monkey.track("ep", episode)
            before = len(monkey.candidates())
            stopping = asyncio.create_task(episode.stop())
            await asyncio.sleep(0)  # stop() has begun: signals sent, the children not yet reaped
            alive = any(c.proc.returncode is None for c in episode.children)
            during = len(monkey.candidates())
            await stopping
            return before, during, alive and episode.stopping
        finally:
            await episode.stop()

    before, during, checked = asyncio.run(main())
    assert (before, during, checked) == (1, 0, True)


BENCH = [
    "--scenes",
    "6",
    "--seeds",
    "1",
    "--methods",
    "commcp,no-cp",
    "--time.t_max=200",
    "--models.replicas=2",
    "--supervise.agents=on-failure",
    "--supervise.max_restarts=50",
    "--timeout",
    "600",
]


def killed_after_it_stopped(log: str, rid: str) -> bool:
    """Whether ``rid``'s last kill came after its robot had stopped (its work done, the
    episode ending: the supervisor's restart is cancelled by the episode's stop).

    A robot has stopped once it says so, or once the sim has written its result line (a
    robot that ran out of time can be killed between the two: seen in CI). A kill the
    supervisor never reported came while it was stopping the ended episode (it reports no
    exit then; seen in CI), so it counts as after the stop when the robot had stopped."""
    marks = [log.find(f"{rid} stopped at "), log.find(f"[sim] robot {rid}: path ")]
    found = [m for m in marks if m >= 0]
    killed = log.rfind(f"[supervisor] {rid} exited with code -9")
    return bool(found) and (killed < 0 or min(found) < killed)


def test_a_kill_after_the_robot_stopped_is_told_apart() -> None:
    log = "[r1] 23:27:51 I r1 agent: r1 stopped at 200.0 s\n[supervisor] r1 exited with code -9; restarting\n"
    assert killed_after_it_stopped(log, "r1")
    early = "[supervisor] r1 exited with code -9; restarting\n[r1] 23:27:51 I r1 agent: r1 stopped at 200.0 s\n"
    assert not killed_after_it_stopped(early, "r1") and not killed_after_it_stopped(log, "r0")
    timed_out = (
        "[sim] robot r0: path 122.1 m, 18 messages sent, 74 steps, finished at 200.0 s (time_out)\n"
        "[supervisor] r0 exited with code -9; restarting in 0.5 s\n"
    )
    assert killed_after_it_stopped(timed_out, "r0") and not killed_after_it_stopped(timed_out, "r1")
    while_stopping = "[sim] robot r0: path 98.0 m, 12 messages sent, 60 steps, finished at 180.2 s (answered)\n"
    assert killed_after_it_stopped(while_stopping, "r0")  # killed as the supervisor stopped the episode
    assert not killed_after_it_stopped("[sim] process cpu: user 1.45 s\n", "r0")  # never stopped, never restarted


def _records(results: Path) -> dict[str, dict[str, Any]]:
    out = {}
    for line in (results / "episodes.jsonl").read_text().splitlines():
        record = json.loads(line)
        out[record["run_id"]] = record
    return out


def _outcome(record: dict[str, Any]) -> dict[str, Any]:
    result = {k: v for k, v in record["result"].items() if k != "wall_time_s"}
    result["robots"] = [{k: v for k, v in r.items() if k not in ("rejoins", "events")} for r in result["robots"]]
    return result


@pytest.mark.slow
@pytest.mark.timeout(2400)
def test_bench_survives_chaos_and_undisturbed_episodes_are_unchanged(
    tmp_path: Path, children: Children, benchmark_data: Path
) -> None:
    data = benchmark_data
    calm, chaos = tmp_path / "calm", tmp_path / "chaos"
    bench(children, "run", str(calm), "--data", str(data), "--jobs", "6", *BENCH, timeout=1200)
    out = bench(
        children,
        "run",
        str(chaos),
        "--data",
        str(data),
        "--jobs",
        "4",
        "--chaos-every",
        "5",
        "--chaos-min-uptime",
        "8",  # episodes' agents live 15-20 s here: 20 s let only the workers be hit (seen in CI)
        "--chaos-seed",
        "1",
        *BENCH,
        timeout=1800,
    )
    undisturbed, disturbed = _records(calm), _records(chaos)
    assert len(undisturbed) == len(disturbed) == 12
    assert all(r["status"] == "ok" for r in undisturbed.values())
    assert all(r["status"] == "ok" for r in disturbed.values()), [r["error"] for r in disturbed.values()]
    kills = [json.loads(line) for line in (chaos / "chaos.jsonl").read_text().splitlines()]
    assert any(k["episode"] == "workers" for k in kills) and any(k["episode"] != "workers" for k in kills), kills
    assert "chaos:" in out
    compared = 0
    for run_id, record in disturbed.items():
        killed = set(record["chaos_kills"])
        rejoins = {r["rid"]: r["rejoins"] for r in record["result"]["robots"]}
        log = (chaos / "logs" / f"{run_id}.log").read_text(errors="replace")
        for rid in killed:
            restarted = record["restarts"].get(rid, 0) >= 1
            assert restarted or killed_after_it_stopped(log, rid), (run_id, record["restarts"])
        assert all(r["lost"] is False for r in record["result"]["robots"]), run_id
        if not killed:
            assert not any(rejoins.values())
            assert _outcome(record) == _outcome(undisturbed[run_id]), run_id
            compared += 1
    assert compared >= 1, "no episode ran without an agent kill: nothing was compared"
