"""``commcp eval run --chaos-every S``: kill a random inference worker or agent every S seconds.

A fault-injection switch for checking that a bench survives the loss of any replaceable
process (pair it with ``--models.replicas=2`` and ``--supervise.agents=on-failure``). Every
S seconds one live process is chosen, with a generator seeded by ``--chaos-seed``, among
the shared workers and the agents of the episodes still running that have been up for
at least ``min_uptime_s`` (3 S, at least 20 s: a process gets the time to come back
before it can be hit again, as independent faults would), and killed with SIGKILL (its
whole process group); one process is killed at most ``max_per_process`` times (3), so every
episode can finish: a rejoin re-lives every past view, and an agent hit again and again late
in a long episode would never catch up. Each kill is appended to ``<results>/chaos.jsonl`` and listed
in its episode's record (``chaos_kills``); the supervisors restart what their policies say.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import random
import signal
import time
from dataclasses import dataclass, field
from pathlib import Path

from commcp_apps.evaluation.records import ChaosKill, append_kill
from commcp_apps.launcher import Child, Supervisor
from commcp_runtime.errors import CommCPError

TARGETS = ("workers", "agents")
WORKERS = "workers"  # the "episode" of a kill among the shared workers


def parse_targets(text: str) -> tuple[str, ...]:
    targets = tuple(t.strip() for t in text.split(",") if t.strip())
    bad = [t for t in targets if t not in TARGETS]
    if bad or not targets:
        raise CommCPError(f"--chaos-targets: a comma-separated subset of {', '.join(TARGETS)}, got {text!r}")
    return targets


@dataclass
class ChaosMonkey:
    every_s: float
    seed: int
    targets: tuple[str, ...]
    log_path: Path
    workers: Supervisor | None = None
    episodes: dict[str, Supervisor] = field(default_factory=dict)
    kills: list[ChaosKill] = field(default_factory=list)
    min_uptime_s: float = -1.0  # default: max(3 every_s, 20 s)
    max_per_process: int = 3  # kills of one process (episode, name) at most: every episode can finish
    _t0: float = field(default_factory=time.monotonic)

    def __post_init__(self) -> None:
        if self.every_s <= 0:
            raise CommCPError(f"--chaos-every must be > 0 seconds, got {self.every_s}")
        if self.min_uptime_s < 0:
            self.min_uptime_s = max(3 * self.every_s, 20.0)
        self._rng = random.Random(self.seed)

    def track(self, run_id: str, group: Supervisor) -> None:
        self.episodes[run_id] = group

    def untrack(self, run_id: str) -> None:
        self.episodes.pop(run_id, None)

    def kills_of(self, run_id: str) -> list[str]:
        return [k.process for k in self.kills if k.episode == run_id]

    def candidates(self) -> list[tuple[str, Child]]:
        out: list[tuple[str, Child]] = []
        now = time.monotonic()

        hits: dict[tuple[str, str], int] = {}
        for k in self.kills:
            key = (k.episode, k.process)
            hits[key] = hits.get(key, 0) + 1

        def up(where: str, c: Child) -> bool:
            return (
                c.proc.returncode is None
                and now - c.started_at >= self.min_uptime_s
                and hits.get((where, c.spec.name), 0) < self.max_per_process
            )

        if WORKERS in self.targets and self.workers is not None:
            out += [(WORKERS, c) for c in self.workers.children if up(WORKERS, c)]
        if "agents" in self.targets:
            for run_id in sorted(self.episodes):
                if self.episodes[run_id].stopping:  # the episode has ended: a kill now tests nothing
                    continue
                out += [
                    (run_id, c)
                    for c in self.episodes[run_id].children
                    if up(run_id, c) and not c.spec.primary and not c.spec.name.startswith("worker")
                ]
        return out

    def strike(self) -> ChaosKill | None:
        """Kill one live candidate; the kill's record (None when there was nothing to kill)."""
        candidates = self.candidates()
        if not candidates:
            return None
        episode, child = candidates[self._rng.randrange(len(candidates))]
        with contextlib.suppress(ProcessLookupError):
            os.killpg(child.proc.pid, signal.SIGKILL)
        kill = ChaosKill(round(time.monotonic() - self._t0, 2), episode, child.spec.name, child.proc.pid)
        self.kills.append(kill)
        append_kill(self.log_path, kill)
        return kill

    async def run(self) -> None:
        while True:
            await asyncio.sleep(self.every_s)
            self.strike()

    def summary(self) -> str:
        workers = sum(1 for k in self.kills if k.episode == WORKERS)
        return (
            f"[bench] chaos: {len(self.kills)} kills ({workers} of workers, {len(self.kills) - workers} of "
            f"agents) logged in {self.log_path}"
        )
