"""The :class:`EpisodeSpec` the sim host serves on ``sim/episode``: what every agent
knows of the episode before it starts (scene, robots, questions, time model, camera)."""

from __future__ import annotations

from commcp_runtime.config import RunConfig
from commcp_runtime.schema import EpisodeSpec, RobotSpec, TimeModel
from sim_host.loading import World
from sim_host.sensors import camera_spec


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
        questions=tuple(q for q, _ in world.questions),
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
