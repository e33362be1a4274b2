"""The sim's episode without a bus: ``SimWorld.step(rid, action) -> Observation``.

Composes the world (navigation, sensors), the episode's bookkeeping and scoring, the
clock's schedule and the record of the robots' publications, with no Zenoh in it, the way
dm_control's ``Environment.step`` composes task, physics and observation. A test drives it
directly; :class:`~sim_host.process.SimHost` wires it to the bus (queries, liveliness,
rejoins, the result's publication).
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Callable

from commcp_runtime.config import RunConfig
from commcp_runtime.geometry import Pose2D
from commcp_runtime.schema import Action, EpisodeResult, Observation, PastView, SenderMark
from sim_host.clock import Scheduler
from sim_host.coverage import FloorCoverage
from sim_host.episode import Episode, action_duration, results_table
from sim_host.faults import PublicationRecord
from sim_host.loading import World
from sim_host.message_precision import record_precision
from sim_host.navigation import MoveResult
from sim_host.pacing import Pacer
from sim_host.sensors import Sensors, camera_of
from sim_host.spec import episode_spec
from sim_host.viz import SimViz

log = logging.getLogger("sim")


class SimWorld:
    """One episode's world, clock and score; every robot's step goes through :meth:`step`.

    ``on_gap(rid, seq)``: the record misses publications of ``rid`` up to ``seq`` (the host
    asks the robot's history for them); ``on_result(result)``: the episode ended.
    """

    def __init__(self, cfg: RunConfig, world: World) -> None:
        self.cfg, self.world = cfg, world
        self.t_max = cfg.time.horizon(world.area_m2)
        self.episode = Episode(world.questions, world.starts, self.t_max)
        self.sensors = Sensors.of_world(world.model, camera_of(cfg.camera), cfg.sim.renderer)
        self.coverage = FloorCoverage(world.model.nav, self.sensors.camera, world.starts)
        self.scheduler = Scheduler(list(world.starts), cfg.time.message_rate, cfg.time.mode == "realtime")
        self.pacer = Pacer(cfg.rerun.live_pace, cfg.rerun.live_warmup_s)
        self.spec = episode_spec(cfg, world, self.t_max)
        self.comm_seq = {rid: -1 for rid in world.starts}  # highest publication seq its actions reported
        self.record = PublicationRecord(cfg.run, list(world.starts))
        self.viz = SimViz(cfg, world.model, list(world.starts), [q for q, _ in world.questions])
        self.result: EpisodeResult | None = None
        self.on_gap: Callable[[str, int], None] | None = None
        self.on_result: Callable[[EpisodeResult], None] | None = None
        self._started = time.perf_counter()

    async def step(self, rid: str, action: Action) -> Observation:
        """Apply ``action`` of ``rid``: its answers and publications, then stop, look or move;
        the observation is released when the clock allows (see :class:`Scheduler`)."""
        robot = self.episode.robots[rid]
        if robot.finished or robot.lost:
            return self._observation(rid, {}, None, done=True, reason="robot already stopped")
        for problem in self.episode.record_answers(rid, action.answers, robot.time):
            log.warning("%s", problem)
        self.viz.answers(self.episode, rid, robot.time, robot.step)
        t = self.scheduler.record_messages(rid, robot.time, action.message_seqs, action.comm_seq)
        self.comm_seq[rid] = max(self.comm_seq[rid], action.comm_seq)
        if self.record.contiguous(rid) < action.comm_seq and self.on_gap is not None:
            self.on_gap(rid, action.comm_seq)
        self.episode.count_publications(rid, action)
        if action.kind == "stop":
            robot.time = min(t, self.t_max)
            self.retire(rid, lost=False)
            return self._observation(rid, {}, None, done=True, reason="stopped")
        moved = None
        if action.kind == "move":
            moved = await self._move(rid, action)
            t += action_duration(robot.pose, moved.pose, moved.path_length, self.cfg.time.speed)
            robot.pose, robot.path_length = moved.pose, robot.path_length + moved.path_length
        done = t >= self.t_max
        robot.time, robot.step = min(t, self.t_max), robot.step + 1
        marks = await self.scheduler.advance(rid, robot.time)
        await self.pacer.wait(robot.time)
        reason = "time budget T_max reached" if done else ""
        obs = await asyncio.to_thread(self._observation, rid, marks, moved, done, reason)
        return obs if action.images else obs.without_images()

    async def _move(self, rid: str, action: Action) -> MoveResult:
        robot = self.episode.robots[rid]
        return await asyncio.to_thread(
            self.world.nav.move, robot.pose, action.goal, action.goal_yaw, self.cfg.time.step_length
        )

    def _observation(
        self, rid: str, marks: dict[str, int], moved: MoveResult | None, done: bool, reason: str
    ) -> Observation:
        robot = self.episode.robots[rid]
        robot.trajectory.append((robot.pose.x, robot.pose.y, robot.time))
        view = PastView(step=robot.step, sim_time=robot.time, pose=(robot.pose.x, robot.pose.y, robot.pose.yaw))
        robot.views.append(view)
        return self.render(rid, view, marks, bool(moved is not None and moved.blocked), done, reason)

    def render(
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

    def retire(self, rid: str, lost: bool) -> None:
        """``rid`` stopped (or was lost): it leaves the schedule; the last one ends the episode."""
        self.episode.retire(rid, lost, self.coverage.robot(rid))
        self.scheduler.retire(rid)
        if self.episode.finished and self.result is None:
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
        if self.on_result is not None:
            self.on_result(result)
        self.viz.result(result)
        print(results_table(result), flush=True)
        self.result = result


def backend_label(cfg: RunConfig) -> str:
    llm, vlm = cfg.models.llm, cfg.models.vlm
    return f"llm={llm.backend}:{llm.name} vlm={vlm.backend}:{vlm.name}"
