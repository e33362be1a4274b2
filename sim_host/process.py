"""``commcp sim``: the sim host process (world, rendering, motion, clock, scoring).

Serves ``sim/episode`` and one ``sim/robot/<rid>/step`` queryable per robot, declares
``alive/sim``, watches the robots' liveliness (a robot that vanishes leaves the schedule
and is reported lost) and publishes the :class:`EpisodeResult` on ``results`` when every
robot has stopped. Step queries are idempotent per ``seq``, so an agent may retry one.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import logging
import time
from pathlib import Path

from commcp_runtime import keys
from commcp_runtime.bus import Bus, BusConfig
from commcp_runtime.config import RunConfig
from commcp_runtime.errors import CommCPError
from commcp_runtime.process import run_async
from commcp_runtime.schema import Action, EpisodeSpec, Observation, RobotSpec, SenderMark, TimeModel
from commcp_runtime.schema.codec import to_json
from sim_host.clock import Scheduler
from sim_host.episode import Episode, action_duration, results_table
from sim_host.loading import World, load_world
from sim_host.navigation import MoveResult
from sim_host.sensors import Sensors, camera_of, camera_spec
from sim_host.viz import SimViz

log = logging.getLogger("sim")
JOIN_TIMEOUT_S = 120.0


class SimHost:
    def __init__(self, cfg: RunConfig, world: World, bus: Bus) -> None:
        self.cfg, self.world, self.bus = cfg, world, bus
        self.t_max = cfg.time.horizon(world.scene.area_m2)
        self.episode = Episode(world.questions, world.starts, self.t_max)
        self.sensors = Sensors(world.scene, camera_of(cfg.camera))
        self.scheduler = Scheduler(list(world.starts), cfg.time.message_rate, cfg.time.mode == "realtime")
        self.spec = self._episode_spec()
        self._steps: dict[tuple[str, int], asyncio.Task[bytes]] = {}
        self._next_seq = {rid: 0 for rid in world.starts}
        self.done = asyncio.Event()
        self._started = time.perf_counter()
        self.viz = SimViz(cfg, world.scene, list(world.starts), [q for q, _ in world.questions])

    def _episode_spec(self) -> EpisodeSpec:
        scene, cfg = self.world.scene, self.cfg
        return EpisodeSpec(
            run=cfg.run, sender="sim", seq=0, sim_time=0.0, scene_id=scene.scene_id,
            area_m2=scene.area_m2, bounds=scene.bounds, rooms=tuple(r.name for r in scene.rooms),
            robots=tuple(RobotSpec(rid=rid, start=(p.x, p.y, p.yaw)) for rid, p in self.world.starts.items()),
            questions=tuple(q for q, _ in self.world.questions),
            time=TimeModel(mode=cfg.time.mode, speed=cfg.time.speed, message_rate=cfg.time.message_rate,
                           t_max=self.t_max, step_length=cfg.time.step_length),
            camera=camera_spec(cfg.camera), seed=cfg.seed,
        )

    # --- bus handlers -----------------------------------------------------------------------

    def serve(self) -> None:
        run = self.cfg.run
        self.bus.queryable(keys.sim_episode(run), self._on_episode)
        for rid in self.world.starts:
            self.bus.queryable(keys.sim_step(run, rid), self._make_step_handler(rid))
        watcher = self.bus.watch_members(keys.alive_robots(run))
        asyncio.get_running_loop().create_task(self._watch_robots(watcher))
        asyncio.get_running_loop().create_task(self._join_deadline())
        self.bus.declare_token(keys.alive_sim(run))

    async def _on_episode(self, _key: str, _payload: bytes) -> bytes:
        return self.spec.to_bytes()

    def _make_step_handler(self, rid: str):  # type: ignore[no-untyped-def]
        async def handler(_key: str, payload: bytes) -> bytes:
            action = Action.from_bytes(payload)
            if action.run != self.cfg.run or action.sender != rid:
                raise CommCPError(f"step for {rid} in run {self.cfg.run} got {action.sender}@{action.run}")
            task = self._steps.get((rid, action.seq))
            if task is None:
                if action.seq != self._next_seq[rid]:
                    raise CommCPError(f"{rid}: expected action seq {self._next_seq[rid]}, got {action.seq}")
                self._next_seq[rid] += 1
                task = asyncio.ensure_future(self._step(rid, action))
                self._steps[(rid, action.seq)] = task
                self._steps.pop((rid, action.seq - 2), None)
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
                log.info("robot %s joined", rid)
            elif not robot.finished and not robot.lost:
                log.warning("robot %s vanished at %.1f s: it leaves the schedule, its questions stay open",
                            rid, robot.time)
                self._retire(rid, lost=True)

    async def _join_deadline(self) -> None:
        await asyncio.sleep(JOIN_TIMEOUT_S)
        for rid, robot in self.episode.robots.items():
            if robot.step == 0 and not robot.lost and not robot.finished and self._next_seq[rid] == 0:
                log.warning("robot %s did not start within %.0f s: run goes on without it", rid, JOIN_TIMEOUT_S)
                self._retire(rid, lost=True)

    # --- stepping ---------------------------------------------------------------------------

    async def _step(self, rid: str, action: Action) -> bytes:
        robot = self.episode.robots[rid]
        if robot.finished or robot.lost:
            return self._observation(rid, {}, None, done=True, reason="robot already stopped").to_bytes()
        for problem in self.episode.record_answers(rid, action.answers, robot.time):
            log.warning("%s", problem)
        self.viz.answers(self.episode, rid, robot.time, robot.step)
        t = self.scheduler.record_messages(rid, robot.time, action.message_seqs, action.comm_seq)
        robot.messages_sent += len(action.message_seqs)
        if action.kind == "stop":
            robot.time = min(t, self.t_max)
            self._retire(rid, lost=False)
            return self._observation(rid, {}, None, done=True, reason="stopped").to_bytes()
        moved = None
        if action.kind == "move":
            moved = await asyncio.to_thread(self.world.nav.move, robot.pose, action.goal, action.goal_yaw,
                                            self.cfg.time.step_length)
            t += action_duration(robot.pose, moved.pose, moved.path_length, self.cfg.time.speed)
            robot.pose, robot.path_length = moved.pose, robot.path_length + moved.path_length
        done = t >= self.t_max
        robot.time, robot.step = min(t, self.t_max), robot.step + 1
        marks = await self.scheduler.advance(rid, robot.time)
        reason = "time budget T_max reached" if done else ""
        return (await asyncio.to_thread(self._observation, rid, marks, moved, done, reason)).to_bytes()

    def _observation(self, rid: str, marks: dict[str, int], moved: MoveResult | None, done: bool,
                     reason: str) -> Observation:
        robot = self.episode.robots[rid]
        sensing = self.sensors.sense(robot.pose)
        robot.trajectory.append((robot.pose.x, robot.pose.y, robot.time))
        frame = sensing.frame
        return Observation(
            run=self.cfg.run, sender="sim", seq=robot.step, sim_time=robot.time, robot=rid, step=robot.step,
            pose=(robot.pose.x, robot.pose.y, robot.pose.yaw), rgb=frame.rgb, depth=frame.depth,
            instance=frame.instance_ids, visible=sensing.visible,
            marks=tuple(SenderMark(sender=s, seq=q) for s, q in sorted(marks.items())),
            path_length=robot.path_length, blocked=bool(moved is not None and moved.blocked),
            done=done, reason=reason,
        )

    def _retire(self, rid: str, lost: bool) -> None:
        robot = self.episode.robots[rid]
        robot.finished, robot.lost = not lost, lost
        self.scheduler.retire(rid)
        if self.episode.finished and not self.done.is_set():
            self._finish()

    def _finish(self) -> None:
        result = self.episode.result(
            self.cfg.run, 1, self.world.scene.scene_id, self.world.scene.area_m2, self.cfg.agent.method,
            self.cfg.seed, time.perf_counter() - self._started, backend_label(self.cfg),
        )
        self.bus.publish(keys.results(self.cfg.run), result.to_bytes())
        self.viz.result(result)
        print(results_table(result), flush=True)
        if self.cfg.output.results:
            path = Path(self.cfg.output.results)
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(json.dumps(to_json(result), indent=1) + "\n")
        self.done.set()


def backend_label(cfg: RunConfig) -> str:
    llm, vlm = cfg.models.llm, cfg.models.vlm
    return f"llm={llm.backend}:{llm.name} vlm={vlm.backend}:{vlm.name}"


def bus_config(cfg: RunConfig) -> BusConfig:
    return BusConfig(mode=cfg.bus.mode, listen=cfg.bus.listen, connect=cfg.bus.connect)


async def serve_sim(cfg: RunConfig, linger_s: float = 1.0) -> int:
    world = await asyncio.to_thread(load_world, cfg)
    async with await Bus.open(bus_config(cfg)) as bus:
        host = SimHost(cfg, world, bus)
        host.serve()
        log.info("scene %s (%.0f m², %d objects), %d robots, %d questions, T_max %.0f s, %s mode",
                 world.scene.scene_id, world.scene.area_m2, len(world.scene.objects), len(world.starts),
                 len(world.questions), host.t_max, cfg.time.mode)
        await host.done.wait()
        await asyncio.sleep(linger_s)  # let the result reach subscribers before the session closes
    return 0


def main(args: argparse.Namespace, overrides: list[str]) -> int:
    from commcp_runtime.cli import config_from_args

    cfg = config_from_args(args, overrides)
    return run_async(lambda: serve_sim(cfg))

