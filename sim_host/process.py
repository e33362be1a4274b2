"""``commcp sim``: the sim host process (world, rendering, motion, clock, scoring).

Serves ``sim/episode``, ``sim/answer-key`` (the stand-in worker's alone) and, per robot,
``sim/robot/<rid>/step`` (idempotent per ``seq``, so an agent may retry one), ``.../rejoin``
and ``.../view`` (for a restarted agent), declares ``alive/sim``, records every robot's
publications, watches the robots' liveliness and publishes the :class:`EpisodeResult` on
``results`` when every robot has stopped or was lost.

A robot whose liveliness token vanishes keeps its place in the schedule for
``robots.rejoin_grace_s``: a restarted agent asks ``rejoin`` and goes on where it was; one
that does not come back in time is retired as lost, its questions open. Exit codes: 0,
or ``EXIT_ALL_LOST`` (3) when every robot of the episode was lost.
"""

from __future__ import annotations

import argparse
import asyncio
import logging
from collections.abc import Coroutine
from pathlib import Path
from typing import Any

from commcp_runtime import keys
from commcp_runtime.bus import Bus, MembershipWatcher, QueryHandler
from commcp_runtime.config import RunConfig
from commcp_runtime.errors import CommCPError
from commcp_runtime.process import run_async
from commcp_runtime.ratelimit import Throttled
from commcp_runtime.schema import Action, EpisodeResult, Rejoin
from commcp_runtime.schema.publications import history_for, unpack_history
from commcp_runtime.schema.transport import HistoryQuery
from sim_host.episode import write_result
from sim_host.loading import World, load_world
from sim_host.rejoin import REJOIN_REFUSED, Instances, instance_of, rejoin_reply, rejoin_state, taken_over, view_index
from sim_host.sim_world import SimWorld
from sim_host.spec import answer_key

log = logging.getLogger("sim")
EXIT_ALL_LOST = 3
RECORD_WAIT_S = 10.0  # how long a rejoin waits for the robot's reported publications to reach the record
FILL_AFTER_S = 1.0  # a gap in a live robot's record is asked from its history after this
# A refused step query is told this and nothing else: not the robot's state, nor the seq the
# sim expects (the details go to the sim's own log, rate-limited).
STEP_REFUSED = "step refused (the sim host's log says why)"


class SimHost:
    """A :class:`SimWorld` on the bus: its queryables, the robots' liveliness, rejoins."""

    def __init__(self, cfg: RunConfig, world: World, bus: Bus) -> None:
        self.cfg, self.world, self.bus = cfg, world, bus
        self.sim = SimWorld(cfg, world)
        self.sim.on_gap = self._on_gap
        self.sim.on_result = self._publish_result
        # the parts of the world the handlers (and tests) read
        self.t_max, self.episode, self.sensors = self.sim.t_max, self.sim.episode, self.sim.sensors
        self.spec, self.record = self.sim.spec, self.sim.record
        self._steps: dict[tuple[str, int], asyncio.Task[bytes]] = {}
        self._next_seq = {rid: 0 for rid in world.starts}
        self.instances = Instances(list(world.starts))  # which process speaks for each robot
        self._grace: dict[str, asyncio.Task[None]] = {}
        self._contact: dict[str, float] = {}  # loop time of a robot's last step or rejoin query
        self._refused = Throttled(log)  # refused step and rejoin queries, counted by kind
        self._members: set[str] = set()
        self._tasks: set[asyncio.Task[None]] = set()
        self.done = asyncio.Event()

    @property
    def result(self) -> EpisodeResult | None:
        return self.sim.result

    # --- bus handlers -----------------------------------------------------------------------

    def serve(self) -> None:
        run = self.cfg.run
        self.bus.subscribe_callback(keys.robot_everything(run), self.record.on_sample)
        self.bus.queryable(keys.sim_episode(run), self._on_episode)
        self.bus.queryable(keys.sim_answer_key(run), self._on_answer_key)
        for rid in self.world.starts:
            self.bus.queryable(keys.sim_step(run, rid), self._make_step_handler(rid))
            self.bus.queryable(keys.sim_rejoin(run, rid), self._make_rejoin_handler(rid))
            self.bus.queryable(keys.sim_view(run, rid), self._make_view_handler(rid))
            self.bus.queryable(keys.sim_history_all(run, rid), self._make_history_handler(rid))
        watcher = self.bus.watch_members(keys.alive_robots(run))
        self._spawn(self._watch_robots(watcher))
        self._spawn(self._join_deadline())
        self.bus.declare_token(keys.alive_sim(run))

    def _spawn(self, coro: Coroutine[Any, Any, None]) -> asyncio.Task[None]:
        task = asyncio.get_running_loop().create_task(coro)
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)
        return task

    async def _on_episode(self, _key: str, _payload: bytes) -> bytes:
        return self.spec.to_bytes()

    async def _on_answer_key(self, _key: str, _payload: bytes) -> bytes:
        return answer_key(self.cfg, self.world).to_bytes()

    def _make_step_handler(self, rid: str) -> QueryHandler:
        async def handler(_key: str, payload: bytes) -> bytes:
            action = Action.from_bytes(payload)
            if action.run != self.cfg.run or action.sender != rid:
                self._refused.warn("foreign", "refused a step of %s sent as %s@%s", rid, action.sender, action.run)
                raise CommCPError(STEP_REFUSED)
            task = self._steps.get((rid, action.seq))
            if task is None:
                if action.seq != self._next_seq[rid]:
                    expected = self._next_seq[rid]
                    self._refused.warn(
                        "seq", "refused a step of %s: action seq %d, expected %d", rid, action.seq, expected
                    )
                    raise CommCPError(STEP_REFUSED)
                self._next_seq[rid] += 1
                task = asyncio.ensure_future(self._step(rid, action))
                self._steps[(rid, action.seq)] = task
                self._steps.pop((rid, action.seq - 2), None)
            self._contact[rid] = asyncio.get_running_loop().time()
            return await asyncio.shield(task)

        return handler

    async def _watch_robots(self, watcher: MembershipWatcher) -> None:
        while True:
            event = await watcher.events.get()
            rid = keys.last_chunk(event.key)
            robot = self.episode.robots.get(rid)
            if robot is None:
                continue
            if event.joined:
                self._members.add(rid)
                log.info("robot %s joined", rid)
                grace = self._grace.pop(rid, None)
                if grace is not None:
                    grace.cancel()
                    log.info("robot %s is back on the bus: its place is kept while it rejoins", rid)
            else:
                self._members.discard(rid)
                if not robot.finished and not robot.lost:
                    self._vanished(rid)

    def _vanished(self, rid: str) -> None:
        """A robot's liveliness token vanished: keep its place for the grace, then retire it."""
        robot, grace = self.episode.robots[rid], self.cfg.robots.rejoin_grace_s
        self.instances.vanished(rid)
        if rid in self._grace:
            return
        robot.event("vanished", f"liveliness token vanished; its place is kept {grace:g} s for it to rejoin")
        log.warning(
            "robot %s vanished at %.1f s: its place in the schedule is kept %g s for it to rejoin "
            "(robots.rejoin_grace_s)",
            rid,
            robot.time,
            grace,
        )
        self._grace[rid] = self._spawn(self._expire(rid, asyncio.get_running_loop().time(), grace))

    async def _expire(self, rid: str, since: float, grace: float) -> None:
        await asyncio.sleep(grace)
        self._grace.pop(rid, None)
        robot = self.episode.robots[rid]
        back = rid in self._members or self._contact.get(rid, -1.0) > since
        if back or robot.finished or robot.lost:
            return
        reason = f"did not rejoin within {grace:g} s after its process vanished"
        robot.event("lost", reason)
        log.warning("robot %s %s: it leaves the schedule, its questions stay open", rid, reason)
        self.sim.retire(rid, lost=True)

    async def _join_deadline(self) -> None:
        timeout = self.cfg.robots.join_timeout_s
        await asyncio.sleep(timeout)
        for rid, robot in self.episode.robots.items():
            if robot.step == 0 and not robot.lost and not robot.finished and self._next_seq[rid] == 0:
                reason = f"did not start within {timeout:g} s (robots.join_timeout_s)"
                robot.event("lost", reason)
                log.warning("robot %s %s: run goes on without it", rid, reason)
                self.sim.retire(rid, lost=True)

    # --- rejoining --------------------------------------------------------------------------

    def _make_rejoin_handler(self, rid: str) -> QueryHandler:
        async def handler(_key: str, payload: bytes) -> bytes:
            return (await self._rejoin(rid, instance_of(payload))).to_bytes()

        return handler

    async def _rejoin(self, rid: str, instance: str = "") -> Rejoin:
        """What a (re)started agent of ``rid`` (process ``instance``) needs: its progress,
        answers and publications; refused unless it proves a restart (sim_host.rejoin).

        A step in flight is waited for, so ``views[-1]`` is the observation the agent gets
        again by re-sending its last action (steps are idempotent per seq).
        """
        robot, next_seq = self.episode.robots[rid], self._next_seq[rid]
        in_flight = self._steps.get((rid, next_seq - 1))
        if in_flight is not None:
            await asyncio.shield(in_flight)
        state = rejoin_state(robot, next_seq)
        verdict = await self.instances.verdict(rid, instance, state[0])
        if verdict == "refused":
            self._refused.warn("rejoin", "refused a rejoin of %s: no restart of it was seen (spurious?)", rid)
            raise CommCPError(REJOIN_REFUSED)
        self._contact[rid] = asyncio.get_running_loop().time()
        if verdict == "new":
            taken_over(robot, self._grace.pop(rid, None), next_seq)
        if not await self.record.wait_contiguous(rid, self.sim.comm_seq[rid], RECORD_WAIT_S):
            log.warning(
                "robot %s rejoins with publications up to %d of %d recorded: its later seqs are renumbered",
                rid,
                self.record.contiguous(rid),
                self.sim.comm_seq[rid],
            )
        own = self.record.payloads(rid)
        return rejoin_reply(
            self.cfg.run, robot, state, next_seq, self.sim.comm_seq[rid], self.episode.committed(rid), own
        )

    def _make_view_handler(self, rid: str) -> QueryHandler:
        async def handler(_key: str, payload: bytes) -> bytes:
            self._contact[rid] = asyncio.get_running_loop().time()
            views = self.episode.robots[rid].views
            view = views[view_index(payload, len(views), rid)]
            return (await asyncio.to_thread(self.sim.render, rid, view, {}, False, False, "re-rendered")).to_bytes()

        return handler

    def _make_history_handler(self, rid: str) -> QueryHandler:
        async def handler(key: str, payload: bytes) -> bytes:
            span = HistoryQuery.from_bytes(payload)
            recorded = self.record.entries(rid)
            return history_for(keys.history_asker(key), recorded[span.first : max(span.last + 1, 0)])

        return handler

    async def _fill_record(self, rid: str, seq: int) -> None:
        """Ask a live robot's history for publications the record missed (so a rejoin has them)."""
        await asyncio.sleep(FILL_AFTER_S)
        first = self.record.contiguous(rid) + 1
        if first > seq:
            return
        try:
            span = HistoryQuery(first=first, last=seq).to_bytes()
            blob = await self.bus.query_one(keys.robot_history(self.cfg.run, rid, keys.RECORD_ASKER), span, timeout=5.0)
            payloads = unpack_history(blob)
        except CommCPError as exc:
            log.info("could not fill %s's publications %d..%d into the record: %s", rid, first, seq, exc)
            return
        for payload in payloads:
            self.record.add(keys.robot_topic(self.cfg.run, rid, "status"), payload)

    # --- stepping ---------------------------------------------------------------------------

    async def _step(self, rid: str, action: Action) -> bytes:
        return (await self.sim.step(rid, action)).to_bytes()

    def _on_gap(self, rid: str, seq: int) -> None:
        self._spawn(self._fill_record(rid, seq))

    def _publish_result(self, result: EpisodeResult) -> None:
        """The episode ended: the result goes on the bus (written by serve_sim, where a disk
        error ends the process: one line, exit 2)."""
        self.bus.publish(keys.results(self.cfg.run), result.to_bytes())
        self.done.set()


async def serve_sim(cfg: RunConfig, linger_s: float = 1.0) -> int:
    world = await asyncio.to_thread(load_world, cfg)
    async with await Bus.open(cfg.bus) as bus:
        host = SimHost(cfg, world, bus)
        try:
            drawing = await asyncio.to_thread(host.sensors.start)
            host.serve()
            for note in world.model.notes:
                log.info("%s", note)
            log.info("%s, T_max %.0f s, %s mode, %s", world.summary(), host.t_max, cfg.time.mode, drawing)
            await host.done.wait()
            if cfg.output.results and host.result is not None:
                write_result(Path(cfg.output.results), host.result)
            await asyncio.sleep(linger_s)  # let the result reach subscribers before the session closes
        finally:
            await asyncio.to_thread(host.sensors.close)
    if all(r.lost for r in host.episode.robots.values()):
        log.error("every robot of run %s was lost: exit code %d", cfg.run, EXIT_ALL_LOST)
        return EXIT_ALL_LOST
    return 0


def main(args: argparse.Namespace, overrides: list[str]) -> int:
    from commcp_runtime.command import config_from_args

    cfg = config_from_args(args, overrides)
    return run_async(lambda: serve_sim(cfg))
