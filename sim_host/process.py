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
import time
from pathlib import Path

from commcp_runtime import keys
from commcp_runtime.bus import Bus
from commcp_runtime.config import RunConfig
from commcp_runtime.errors import CommCPError
from commcp_runtime.geometry import Pose2D
from commcp_runtime.process import run_async
from commcp_runtime.ratelimit import Throttled
from commcp_runtime.schema import Action, EpisodeResult, Observation, PastView, Rejoin, SenderMark
from commcp_runtime.schema.publications import history_for, unpack_history
from commcp_runtime.schema.transport import HistoryQuery
from sim_host.clock import Scheduler
from sim_host.coverage import FloorCoverage
from sim_host.episode import Episode, action_duration, results_table, write_result
from sim_host.faults import PublicationRecord
from sim_host.loading import World, load_world
from sim_host.message_precision import record_precision
from sim_host.navigation import MoveResult
from sim_host.pacing import Pacer
from sim_host.rejoin import REJOIN_REFUSED, Instances, instance_of, rejoin_reply, rejoin_state, taken_over, view_index
from sim_host.sensors import Sensors, camera_of
from sim_host.spec import answer_key, episode_spec
from sim_host.viz import SimViz

log = logging.getLogger("sim")
EXIT_ALL_LOST = 3
RECORD_WAIT_S = 10.0  # how long a rejoin waits for the robot's reported publications to reach the record
FILL_AFTER_S = 1.0  # a gap in a live robot's record is asked from its history after this
# A refused step query is told this and nothing else: not the robot's state, nor the seq the
# sim expects (the details go to the sim's own log, rate-limited).
STEP_REFUSED = "step refused (the sim host's log says why)"


class SimHost:
    def __init__(self, cfg: RunConfig, world: World, bus: Bus) -> None:
        self.cfg, self.world, self.bus = cfg, world, bus
        self.t_max = cfg.time.horizon(world.area_m2)
        self.episode = Episode(world.questions, world.starts, self.t_max)
        self.sensors = Sensors.of_world(world.model, camera_of(cfg.camera), cfg.sim.renderer)
        self.coverage = FloorCoverage(world.model.nav, self.sensors.camera, world.starts)
        self.scheduler = Scheduler(list(world.starts), cfg.time.message_rate, cfg.time.mode == "realtime")
        self.pacer = Pacer(cfg.rerun.live_pace, cfg.rerun.live_warmup_s)
        self.spec = episode_spec(cfg, world, self.t_max)
        self._steps: dict[tuple[str, int], asyncio.Task[bytes]] = {}
        self._next_seq = {rid: 0 for rid in world.starts}
        self._comm_seq = {rid: -1 for rid in world.starts}  # highest publication seq its actions reported
        self.record = PublicationRecord(cfg.run, list(world.starts))
        self.instances = Instances(list(world.starts))  # which process speaks for each robot
        self._grace: dict[str, asyncio.Task[None]] = {}
        self._contact: dict[str, float] = {}  # loop time of a robot's last step or rejoin query
        self._refused = Throttled(log)  # refused step and rejoin queries, counted by kind
        self._members: set[str] = set()
        self._tasks: set[asyncio.Task[None]] = set()
        self.done = asyncio.Event()
        self.result: EpisodeResult | None = None
        self._started = time.perf_counter()
        self.viz = SimViz(cfg, world.model, list(world.starts), [q for q, _ in world.questions])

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

    def _spawn(self, coro) -> asyncio.Task[None]:  # type: ignore[no-untyped-def]
        task = asyncio.get_running_loop().create_task(coro)
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)
        return task

    async def _on_episode(self, _key: str, _payload: bytes) -> bytes:
        return self.spec.to_bytes()

    async def _on_answer_key(self, _key: str, _payload: bytes) -> bytes:
        return answer_key(self.cfg, self.world).to_bytes()

    def _make_step_handler(self, rid: str):  # type: ignore[no-untyped-def]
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

    async def _watch_robots(self, watcher) -> None:  # type: ignore[no-untyped-def]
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
        self._retire(rid, lost=True)

    async def _join_deadline(self) -> None:
        timeout = self.cfg.robots.join_timeout_s
        await asyncio.sleep(timeout)
        for rid, robot in self.episode.robots.items():
            if robot.step == 0 and not robot.lost and not robot.finished and self._next_seq[rid] == 0:
                reason = f"did not start within {timeout:g} s (robots.join_timeout_s)"
                robot.event("lost", reason)
                log.warning("robot %s %s: run goes on without it", rid, reason)
                self._retire(rid, lost=True)

    # --- rejoining --------------------------------------------------------------------------

    def _make_rejoin_handler(self, rid: str):  # type: ignore[no-untyped-def]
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
        if not await self.record.wait_contiguous(rid, self._comm_seq[rid], RECORD_WAIT_S):
            log.warning(
                "robot %s rejoins with publications up to %d of %d recorded: its later seqs are renumbered",
                rid,
                self.record.contiguous(rid),
                self._comm_seq[rid],
            )
        own = self.record.payloads(rid)
        return rejoin_reply(self.cfg.run, robot, state, next_seq, self._comm_seq[rid], self.episode.committed(rid), own)

    def _make_view_handler(self, rid: str):  # type: ignore[no-untyped-def]
        async def handler(_key: str, payload: bytes) -> bytes:
            self._contact[rid] = asyncio.get_running_loop().time()
            views = self.episode.robots[rid].views
            view = views[view_index(payload, len(views), rid)]
            return (await asyncio.to_thread(self._render, rid, view, {}, False, False, "re-rendered")).to_bytes()

        return handler

    def _make_history_handler(self, rid: str):  # type: ignore[no-untyped-def]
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
        robot = self.episode.robots[rid]
        if robot.finished or robot.lost:
            return self._observation(rid, {}, None, done=True, reason="robot already stopped").to_bytes()
        for problem in self.episode.record_answers(rid, action.answers, robot.time):
            log.warning("%s", problem)
        self.viz.answers(self.episode, rid, robot.time, robot.step)
        t = self.scheduler.record_messages(rid, robot.time, action.message_seqs, action.comm_seq)
        self._comm_seq[rid] = max(self._comm_seq[rid], action.comm_seq)
        if self.record.contiguous(rid) < action.comm_seq:
            self._spawn(self._fill_record(rid, action.comm_seq))
        self.episode.count_publications(rid, action)
        if action.kind == "stop":
            robot.time = min(t, self.t_max)
            self._retire(rid, lost=False)
            return self._observation(rid, {}, None, done=True, reason="stopped").to_bytes()
        moved = None
        if action.kind == "move":
            moved = await asyncio.to_thread(
                self.world.nav.move, robot.pose, action.goal, action.goal_yaw, self.cfg.time.step_length
            )
            t += action_duration(robot.pose, moved.pose, moved.path_length, self.cfg.time.speed)
            robot.pose, robot.path_length = moved.pose, robot.path_length + moved.path_length
        done = t >= self.t_max
        robot.time, robot.step = min(t, self.t_max), robot.step + 1
        marks = await self.scheduler.advance(rid, robot.time)
        await self.pacer.wait(robot.time)
        reason = "time budget T_max reached" if done else ""
        obs = await asyncio.to_thread(self._observation, rid, marks, moved, done, reason)
        return (obs if action.images else obs.without_images()).to_bytes()

    def _observation(
        self, rid: str, marks: dict[str, int], moved: MoveResult | None, done: bool, reason: str
    ) -> Observation:
        robot = self.episode.robots[rid]
        robot.trajectory.append((robot.pose.x, robot.pose.y, robot.time))
        view = PastView(step=robot.step, sim_time=robot.time, pose=(robot.pose.x, robot.pose.y, robot.pose.yaw))
        robot.views.append(view)
        return self._render(rid, view, marks, bool(moved is not None and moved.blocked), done, reason)

    def _render(
        self, rid: str, view: PastView, marks: dict[str, int], blocked: bool, done: bool, reason: str
    ) -> Observation:
        """The observation of ``rid`` at ``view`` (rendering is a pure function of the pose)."""
        robot = self.episode.robots[rid]
        sensing = self.sensors.sense(Pose2D(*view.pose))
        frame = sensing.frame
        self.coverage.observe(rid, Pose2D(*view.pose), frame.depth)
        return Observation(
            run=self.cfg.run,
            sender="sim",
            seq=view.step,
            sim_time=view.sim_time,
            robot=rid,
            step=view.step,
            pose=view.pose,
            rgb=frame.rgb,
            depth=frame.depth,
            instance=frame.instance_ids,
            visible=sensing.visible,
            marks=tuple(SenderMark(sender=s, seq=q) for s, q in sorted(marks.items())),
            path_length=robot.path_length,
            blocked=blocked,
            done=done,
            reason=reason,
        )

    def _retire(self, rid: str, lost: bool) -> None:
        self.episode.retire(rid, lost, self.coverage.robot(rid))
        self.scheduler.retire(rid)
        if self.episode.finished and not self.done.is_set():
            self._finish()

    def _finish(self) -> None:
        result = self.episode.result(
            self.cfg.run,
            1,
            self.world.scene.scene_id,
            self.world.area_m2,
            self.cfg.agent.method,
            self.cfg.seed,
            time.perf_counter() - self._started,
            backend_label(self.cfg),
            self.coverage.team(),
            record_precision(self.world, self.record),  # messages against the answer key
        )
        self.bus.publish(keys.results(self.cfg.run), result.to_bytes())
        self.viz.result(result)
        print(results_table(result), flush=True)
        self.result = result  # written by serve_sim, where a disk error ends the process: one line, exit 2
        self.done.set()


def backend_label(cfg: RunConfig) -> str:
    llm, vlm = cfg.models.llm, cfg.models.vlm
    return f"llm={llm.backend}:{llm.name} vlm={vlm.backend}:{vlm.name}"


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
