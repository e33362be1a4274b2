"""Hand-built scenes with known geometry for the sim host tests."""

from __future__ import annotations

import pytest

from sim_host.world.model import Door, Room, Scene, SceneObject, Wall


def box(
    instance_id: int,
    category: str,
    position: tuple[float, float, float],
    size: tuple[float, float, float],
    room: str = "room",
    host: int = 0,
) -> SceneObject:
    return SceneObject(instance_id, category, "red", (190, 40, 40), position, size, 0.0, room, "", host)


def two_rooms(objects: tuple[SceneObject, ...] = ()) -> Scene:
    """10 x 4 m split at x = 5 by a wall with a 0.9 m door centred at y = 1.0."""
    rooms = (Room("left", "living room", (0.0, 0.0, 5.0, 4.0)), Room("right", "kitchen", (5.0, 0.0, 10.0, 4.0)))
    walls = (
        Wall((0.0, 0.0), (10.0, 0.0)),
        Wall((0.0, 4.0), (10.0, 4.0)),
        Wall((0.0, 0.0), (0.0, 4.0)),
        Wall((10.0, 0.0), (10.0, 4.0)),
        Wall((5.0, 0.0), (5.0, 4.0), ((0.55, 1.45),)),
    )
    doors = (Door((5.0, 1.0), 0.9, False, ("left", "right")),)
    return Scene("two-rooms", 0, (0.0, 0.0, 10.0, 4.0), rooms, walls, doors, objects)


@pytest.fixture
def empty_two_rooms() -> Scene:
    return two_rooms()
