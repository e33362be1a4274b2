"""Furniture and small objects, placed room by room from the furniture tables
(:mod:`sim_host.world.furniture`).

Furniture is placed by rejection sampling: inside the room, clear of other furniture and
of the space in front of doors, and never splitting the room's navigable space into two
parts (checked on the same occupancy grid the navigation uses), so every free cell of a
home stays reachable. Small objects go on top of (or beside) their host furniture.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np

from commcp_runtime import household as hh
from commcp_runtime.grid import GridSpec
from sim_host.world import occupancy
from sim_host.world.furniture import FurnitureSpec, Size, SmallObjectSpec, furniture_for_room, small_objects_for_host
from sim_host.world.layout import FloorPlan
from sim_host.world.model import WALL_THICKNESS, Rect, Room, SceneObject

ROBOT_RADIUS = 0.2
GRID_CELL = 0.1
ATTEMPTS = 25
# Space kept around free-standing furniture (for walking round it) and wall furniture.
CLEARANCE_FREE = 0.4
CLEARANCE_WALL = 0.05
DOOR_KEEPOUT = 1.2  # depth of the clear zone on both sides of a doorway
_QUARTERS = (0.0, math.pi / 2.0, math.pi, -math.pi / 2.0)


@dataclass
class _RoomState:
    """What has been placed in one room so far (mutable while furnishing it)."""

    room: Room
    interior: Rect
    spec: GridSpec
    walls_free: occupancy.BoolGrid
    wall_obstacles: occupancy.BoolGrid
    keepouts: list[Rect]
    boxes: list[Rect] = field(default_factory=list)  # footprints with clearance
    obstacles: list[occupancy.Box2D] = field(default_factory=list)


def furnish(rng: np.random.Generator, plan: FloorPlan) -> tuple[SceneObject, ...]:
    """All objects of the plan, with instance ids 1, 2, ... in placement order."""
    ids = itertools.count(1)
    objects: list[SceneObject] = []
    for room in plan.rooms:
        state = _room_state(room, plan)
        for furniture in _furnish_room(rng, state, ids):
            objects.append(furniture)
            objects.extend(_small_objects(rng, state, furniture, ids))
    return tuple(objects)


def _room_state(room: Room, plan: FloorPlan) -> _RoomState:
    half = WALL_THICKNESS / 2.0
    x0, y0, x1, y1 = room.rect
    interior = (x0 + half, y0 + half, x1 - half, y1 - half)
    spec = GridSpec.covering(room.rect, GRID_CELL)
    wall_obstacles = occupancy.rasterize(spec, occupancy.wall_boxes(plan.walls))
    free = occupancy.inside_rects(spec, [room.rect]) & ~occupancy.inflate(wall_obstacles, ROBOT_RADIUS, GRID_CELL)
    keepouts: list[Rect] = []
    for door in plan.doors:
        if room.name in door.rooms:
            reach = door.width / 2.0 + ROBOT_RADIUS
            cx, cy = door.center
            if door.along_x:
                keepouts.append((cx - reach, cy - DOOR_KEEPOUT, cx + reach, cy + DOOR_KEEPOUT))
            else:
                keepouts.append((cx - DOOR_KEEPOUT, cy - reach, cx + DOOR_KEEPOUT, cy + reach))
    return _RoomState(room, interior, spec, free, wall_obstacles, keepouts)


def _furnish_room(rng: np.random.Generator, state: _RoomState, ids: Iterator[int]) -> Iterator[SceneObject]:
    # Required and large pieces first, while there is room for them.
    specs = sorted(furniture_for_room(state.room.room_type), key=lambda f: (-f.count[0], -f.size[0] * f.size[1]))
    for spec in specs:
        for _ in range(int(rng.integers(spec.count[0], spec.count[1] + 1))):
            placed = _place_furniture(rng, state, spec)
            if placed is not None:
                x, y, yaw = placed
                yield _make_object(
                    rng,
                    next(ids),
                    spec.category,
                    spec.size,
                    spec.colours,
                    spec.states,
                    (x, y, spec.size[2] / 2.0),
                    yaw,
                    state.room.name,
                )


def _place_furniture(
    rng: np.random.Generator, state: _RoomState, spec: FurnitureSpec
) -> tuple[float, float, float] | None:
    w, d = spec.size[0], spec.size[1]
    for _ in range(ATTEMPTS):
        if spec.against_wall:
            pose = _wall_pose(rng, state.interior, w, d)
            clearance = CLEARANCE_WALL
        else:
            pose = _free_pose(rng, state.interior, w, d)
            clearance = CLEARANCE_FREE
        if pose is not None and _accept(state, (pose[0], pose[1], w / 2, d / 2, pose[2]), clearance):
            return pose
    return None


def _wall_pose(rng: np.random.Generator, interior: Rect, w: float, d: float) -> tuple[float, float, float] | None:
    """Back against a random wall: yaw turns the piece's front (+y) into the room."""
    x0, y0, x1, y1 = interior
    side = int(rng.integers(4))  # south, north, west, east
    length = (x1 - x0) if side < 2 else (y1 - y0)
    if w > length:
        return None
    along = float(rng.uniform(-(length - w) / 2.0, (length - w) / 2.0))
    gap = 0.01  # do not touch the wall: depth rays would tie between the two faces
    if side == 0:
        return (round((x0 + x1) / 2 + along, 2), y0 + d / 2 + gap, _QUARTERS[0])
    if side == 1:
        return (round((x0 + x1) / 2 + along, 2), y1 - d / 2 - gap, _QUARTERS[2])
    if side == 2:
        return (x0 + d / 2 + gap, round((y0 + y1) / 2 + along, 2), _QUARTERS[3])
    return (x1 - d / 2 - gap, round((y0 + y1) / 2 + along, 2), _QUARTERS[1])


def _free_pose(rng: np.random.Generator, interior: Rect, w: float, d: float) -> tuple[float, float, float] | None:
    yaw = _QUARTERS[int(rng.integers(4))]
    hx, hy = _half_extents(w / 2, d / 2, yaw)
    x0, y0, x1, y1 = interior
    if 2 * hx > x1 - x0 or 2 * hy > y1 - y0:
        return None
    x = round(float(rng.uniform(x0 + hx, x1 - hx)), 2)
    y = round(float(rng.uniform(y0 + hy, y1 - hy)), 2)
    return (x, y, yaw)


def _half_extents(hw: float, hd: float, yaw: float) -> tuple[float, float]:
    """Axis-aligned half extents of a box turned by yaw."""
    c, s = abs(math.cos(yaw)), abs(math.sin(yaw))
    return (c * hw + s * hd, s * hw + c * hd)


def _aabb(box: occupancy.Box2D, pad: float = 0.0) -> Rect:
    hx, hy = _half_extents(box[2], box[3], box[4])
    return (box[0] - hx - pad, box[1] - hy - pad, box[0] + hx + pad, box[1] + hy + pad)


def _overlaps(a: Rect, b: Rect) -> bool:
    return a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]


def _inside(inner: Rect, outer: Rect) -> bool:
    eps = 1e-6
    return (
        inner[0] >= outer[0] - eps
        and inner[1] >= outer[1] - eps
        and inner[2] <= outer[2] + eps
        and inner[3] <= outer[3] + eps
    )


def _accept(state: _RoomState, box: occupancy.Box2D, clearance: float) -> bool:
    """Place the box if it fits and keeps the room's free space in one piece."""
    footprint = _aabb(box)
    padded = _aabb(box, clearance)
    if not _inside(footprint, state.interior):
        return False
    if any(_overlaps(footprint, k) for k in state.keepouts):
        return False
    if any(_overlaps(padded, other) for other in state.boxes):
        return False
    obstacles = occupancy.rasterize(state.spec, [*state.obstacles, box], state.wall_obstacles.copy())
    free = state.walls_free & ~occupancy.inflate(obstacles, ROBOT_RADIUS, GRID_CELL)
    if occupancy.component_count(free) != 1:
        return False
    state.boxes.append(padded)
    state.obstacles.append(box)
    return True


def _small_objects(
    rng: np.random.Generator, state: _RoomState, host: SceneObject, ids: Iterator[int]
) -> Iterator[SceneObject]:
    on_top: list[Rect] = []  # host-local footprints already on the host's top
    for spec in small_objects_for_host(host.category):
        for _ in range(int(rng.integers(spec.count[0], spec.count[1] + 1))):
            local = _floor_spot(rng, state, host, spec) if spec.on_floor else _top_spot(rng, host, spec, on_top)
            if local is None:
                continue
            x, y = _to_world(host, local)
            z = spec.size[2] / 2.0 + (0.0 if spec.on_floor else host.size[2])
            yield _make_object(
                rng,
                next(ids),
                spec.category,
                spec.size,
                spec.colours,
                spec.states,
                (x, y, round(z, 3)),
                host.yaw,
                state.room.name,
                host=host.instance_id,
            )


def _to_world(host: SceneObject, local: tuple[float, float]) -> tuple[float, float]:
    c, s = math.cos(host.yaw), math.sin(host.yaw)
    u, v = local
    return (round(host.position[0] + c * u - s * v, 3), round(host.position[1] + s * u + c * v, 3))


def _top_spot(
    rng: np.random.Generator, host: SceneObject, spec: SmallObjectSpec, taken: list[Rect]
) -> tuple[float, float] | None:
    """A free spot on the host's top, in host-local coordinates."""
    room_u, room_v = (host.size[0] - spec.size[0]) / 2.0, (host.size[1] - spec.size[1]) / 2.0
    if room_u < 0 or room_v < 0:
        return None
    for _ in range(ATTEMPTS // 2):
        u = round(float(rng.uniform(-room_u, room_u)), 2)
        v = round(float(rng.uniform(-room_v, room_v)), 2)
        rect = (u - spec.size[0] / 2, v - spec.size[1] / 2, u + spec.size[0] / 2, v + spec.size[1] / 2)
        if not any(_overlaps(rect, other) for other in taken):
            taken.append(rect)
            return (u, v)
    return None


def _floor_spot(
    rng: np.random.Generator, state: _RoomState, host: SceneObject, spec: SmallObjectSpec
) -> tuple[float, float] | None:
    """A spot on the floor in front of or beside the host, in host-local coordinates."""
    w, d = spec.size[0], spec.size[1]
    gap = 0.03
    fronts = [
        (0.0, (host.size[1] + d) / 2 + gap),
        (-(host.size[0] + w) / 2 - gap, 0.0),
        ((host.size[0] + w) / 2 + gap, 0.0),
    ]
    for index in rng.permutation(len(fronts)):
        local = fronts[int(index)]
        x, y = _to_world(host, local)
        box = (x, y, w / 2, d / 2, host.yaw)
        if spec.size[2] < occupancy.MIN_OBSTACLE_HEIGHT:
            # Flat things (mats) may lie in walkways but not under furniture.
            footprint = _aabb(box)
            fits = _inside(footprint, state.interior) and not any(
                _overlaps(_aabb(b), footprint) for b in state.obstacles
            )
        else:
            fits = _accept(state, box, CLEARANCE_WALL)
        if fits:
            return local
    return None


def _make_object(
    rng: np.random.Generator,
    instance_id: int,
    category: str,
    size: Size,
    colours: tuple[str, ...],
    states: tuple[str, ...],
    position: tuple[float, float, float],
    yaw: float,
    room: str,
    host: int = 0,
) -> SceneObject:
    colour = colours[int(rng.integers(len(colours)))]
    state = states[int(rng.integers(len(states)))] if states else ""
    x, y, z = position
    return SceneObject(
        instance_id,
        category,
        colour,
        hh.COLOURS[colour],
        (round(x, 3), round(y, 3), round(z, 3)),
        size,
        yaw,
        room,
        state,
        host,
    )
