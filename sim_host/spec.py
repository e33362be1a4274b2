"""What the sim host serves about an episode: the :class:`EpisodeSpec` on ``sim/episode``,
what every agent knows before it starts (scene, robots, questions as worded, time model,
camera; nothing that needs the ground truth), and the :class:`AnswerKey` on
``sim/answer-key``, the scene knowledge the stand-in worker plays its model with (the
access control gives that key to the worker alone)."""

from __future__ import annotations

from commcp_runtime.config import RunConfig
from commcp_runtime.schema import AnswerKey, EpisodeSpec, RobotSpec, RoomObjects, TimeModel
from sim_host.loading import World
from sim_host.sensors import camera_spec
from sim_host.world import Scene


def episode_spec(cfg: RunConfig, world: World, t_max: float) -> EpisodeSpec:
    scene = world.scene
    return EpisodeSpec(
        run=cfg.run,
        sender="sim",
        seq=0,
        sim_time=0.0,
        scene_id=scene.scene_id,
        area_m2=world.area_m2,
        bounds=scene.bounds,
        rooms=tuple(r.name for r in scene.rooms),
        robots=tuple(RobotSpec(rid=rid, start=(p.x, p.y, p.yaw)) for rid, p in world.starts.items()),
        questions=tuple(q.public() for q, _ in world.questions),
        time=TimeModel(
            mode=cfg.time.mode,
            speed=cfg.time.speed,
            message_rate=cfg.time.message_rate,
            t_max=t_max,
            step_length=cfg.time.step_length,
        ),
        camera=camera_spec(cfg.camera),
        seed=cfg.seed,
    )


def answer_key(cfg: RunConfig, world: World) -> AnswerKey:
    """The run's answer key: every room of its scene with the instance ids of its objects."""
    return scene_answer_key(cfg.run, world.scene)


def scene_answer_key(run: str, scene: Scene) -> AnswerKey:
    """Every room of ``scene`` with the instance ids of its objects."""
    rooms = tuple(
        RoomObjects(room=r.name, objects=tuple(sorted(o.instance_id for o in scene.objects if o.room == r.name)))
        for r in scene.rooms
    )
    return AnswerKey(run=run, sender="sim", seq=0, sim_time=0.0, scene_id=scene.scene_id, rooms=rooms)
