"""The sim host's world: scene model, procedural households, scene files, occupancy."""

from sim_host.world.generate import SIZE_CLASSES, generate_scene
from sim_host.world.io import dumps_scene, load_scene, loads_scene, save_scene
from sim_host.world.model import Door, Room, Scene, SceneObject, Wall

__all__ = [
    "SIZE_CLASSES",
    "Door",
    "Room",
    "Scene",
    "SceneObject",
    "Wall",
    "dumps_scene",
    "generate_scene",
    "load_scene",
    "loads_scene",
    "save_scene",
]
