"""Procedural floor plans: a rectangle partitioned recursively into rooms, joined by doors.

Every split of the partition is one interior wall, so walls never overlap. Doors form a
random spanning tree over the room adjacency graph (plus a few extra loops), so the plan
is always one connected home.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from commcp_runtime.household import ROOM_TYPES
from sim_host.world.model import Door, Rect, Room, Wall

MIN_ROOM_SIDE = 2.5
DOOR_WIDTH = 0.9
# Distance kept between a door jamb and the end of the shared wall (a perpendicular wall).
DOOR_MARGIN = 0.3
EXTRA_DOOR_PROBABILITY = 0.2
AREA_PER_ROOM_M2 = 22.0

_BASE_TYPES = ("living room", "kitchen", "bedroom", "bathroom")
_EXTRA_WEIGHTS = {"bedroom": 3.0, "bathroom": 1.5, "dining room": 1.5, "office": 1.2, "hallway": 1.0, "laundry": 1.0}
_MAX_PER_TYPE = {
    "living room": 1,
    "kitchen": 1,
    "dining room": 1,
    "laundry": 1,
    "office": 2,
    "hallway": 2,
    "bathroom": 3,
    "bedroom": 5,
}
# Larger rectangles go to types that are usually larger.
_SIZE_RANK = {
    t: i
    for i, t in enumerate(
        ("living room", "dining room", "bedroom", "kitchen", "office", "hallway", "laundry", "bathroom")
    )
}
assert set(_SIZE_RANK) == set(ROOM_TYPES)


@dataclass(frozen=True)
class FloorPlan:
    bounds: Rect
    rooms: tuple[Room, ...]
    walls: tuple[Wall, ...]
    doors: tuple[Door, ...]


@dataclass(frozen=True)
class _Split:
    """A partition cut: a wall at ``fixed`` running along x (or y) from ``lo`` to ``hi``."""

    along_x: bool
    fixed: float
    lo: float
    hi: float


@dataclass(frozen=True)
class _Adjacency:
    a: int
    b: int
    split: _Split  # the shared stretch of wall (lo..hi is the overlap only)


def _snap(value: float, step: float = 0.1) -> float:
    return round(round(value / step) * step, 3)


def generate_floor_plan(rng: np.random.Generator, area_m2: float) -> FloorPlan:
    """A connected multi-room plan of about ``area_m2`` (retries unlucky partitions)."""
    for _ in range(100):
        plan = _try_plan(rng, area_m2)
        if plan is not None:
            return plan
    raise RuntimeError(f"no connected floor plan found for {area_m2:.0f} m2")


def _try_plan(rng: np.random.Generator, area_m2: float) -> FloorPlan | None:
    aspect = float(rng.uniform(1.0, 1.7))
    width = _snap(math.sqrt(area_m2 * aspect))
    depth = _snap(area_m2 / width)
    bounds: Rect = (0.0, 0.0, width, depth)
    n_rooms = int(np.clip(round(area_m2 / AREA_PER_ROOM_M2), 4, 15))
    rects, splits = _partition(rng, bounds, n_rooms)
    adjacency = _adjacency(rects)
    chosen = _door_edges(rng, len(rects), adjacency)
    if chosen is None:
        return None
    rooms = _name_rooms(rects, _room_types(rng, len(rects)))
    doors = tuple(_place_door(rng, adj, rooms) for adj in chosen)
    return FloorPlan(bounds, rooms, _walls(bounds, splits, doors), doors)


def _partition(rng: np.random.Generator, bounds: Rect, n_rooms: int) -> tuple[list[Rect], list[_Split]]:
    """Split the largest splittable rectangle across its longer side until n rooms."""
    rects, splits = [bounds], []
    while len(rects) < n_rooms:
        order = sorted(range(len(rects)), key=lambda i: -_area(rects[i]))
        index = next((i for i in order if _longer_side(rects[i]) >= 2 * MIN_ROOM_SIDE), None)
        if index is None:
            break
        x0, y0, x1, y1 = rects.pop(index)
        cut_x = (x1 - x0) >= (y1 - y0)
        lo, hi = (x0, x1) if cut_x else (y0, y1)
        cut = _snap(lo + float(rng.uniform(0.35, 0.65)) * (hi - lo))
        cut = min(max(cut, lo + MIN_ROOM_SIDE), hi - MIN_ROOM_SIDE)
        if cut_x:  # a wall at x = cut, running along y
            rects += [(x0, y0, cut, y1), (cut, y0, x1, y1)]
            splits.append(_Split(False, cut, y0, y1))
        else:
            rects += [(x0, y0, x1, cut), (x0, cut, x1, y1)]
            splits.append(_Split(True, cut, x0, x1))
    return rects, splits


def _area(rect: Rect) -> float:
    return (rect[2] - rect[0]) * (rect[3] - rect[1])


def _longer_side(rect: Rect) -> float:
    return max(rect[2] - rect[0], rect[3] - rect[1])


def _adjacency(rects: list[Rect]) -> list[_Adjacency]:
    """Room pairs sharing a stretch of wall long enough for a door."""
    need = DOOR_WIDTH + 2 * DOOR_MARGIN
    found: list[_Adjacency] = []
    for a, ra in enumerate(rects):
        for b in range(a + 1, len(rects)):
            rb = rects[b]
            for along_x, k in ((False, 0), (True, 1)):  # k: the coordinate that is shared
                fixed = _shared_edge(ra[k], ra[k + 2], rb[k], rb[k + 2])
                if fixed is None:
                    continue
                j = 1 - k
                lo, hi = max(ra[j], rb[j]), min(ra[j + 2], rb[j + 2])
                if hi - lo >= need - 1e-9:
                    found.append(_Adjacency(a, b, _Split(along_x, fixed, lo, hi)))
    return found


def _shared_edge(a0: float, a1: float, b0: float, b1: float) -> float | None:
    if abs(a1 - b0) < 1e-6:
        return a1
    if abs(b1 - a0) < 1e-6:
        return a0
    return None


def _door_edges(rng: np.random.Generator, n_rooms: int, adjacency: list[_Adjacency]) -> list[_Adjacency] | None:
    """A random spanning tree of the adjacency graph plus a few extra doors, or None."""
    parent = list(range(n_rooms))

    def root(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    chosen: list[_Adjacency] = []
    for index in rng.permutation(len(adjacency)):
        adj = adjacency[int(index)]
        ra, rb = root(adj.a), root(adj.b)
        extra = float(rng.uniform()) < EXTRA_DOOR_PROBABILITY
        if ra != rb or extra:
            parent[ra] = rb
            chosen.append(adj)
    if len({root(i) for i in range(n_rooms)}) != 1:
        return None
    return sorted(chosen, key=lambda adj: (adj.a, adj.b))


def _room_types(rng: np.random.Generator, n_rooms: int) -> list[str]:
    types = list(_BASE_TYPES[:n_rooms])
    while len(types) < n_rooms:
        options = [t for t, w in _EXTRA_WEIGHTS.items() if types.count(t) < _MAX_PER_TYPE[t]]
        weights = np.array([_EXTRA_WEIGHTS[t] for t in options])
        types.append(options[int(rng.choice(len(options), p=weights / weights.sum()))])
    return sorted(types, key=lambda t: _SIZE_RANK[t])


def _name_rooms(rects: list[Rect], types: list[str]) -> tuple[Room, ...]:
    """Largest rectangles get the usually-larger types; repeated types are numbered."""
    by_size = sorted(range(len(rects)), key=lambda i: -_area(rects[i]))
    type_of = {rect_index: types[rank] for rank, rect_index in enumerate(by_size)}
    seen: dict[str, int] = {}
    rooms: list[Room] = []
    for rect_index in by_size:
        room_type = type_of[rect_index]
        seen[room_type] = seen.get(room_type, 0) + 1
        total = types.count(room_type)
        name = f"{room_type} {seen[room_type]}" if total > 1 else room_type
        rooms.append(Room(name, room_type, rects[rect_index]))
    # Keep the partition's order so that room indices match adjacency indices.
    order = {rect_index: k for k, rect_index in enumerate(by_size)}
    return tuple(rooms[order[i]] for i in range(len(rects)))


def _place_door(rng: np.random.Generator, adj: _Adjacency, rooms: tuple[Room, ...]) -> Door:
    split = adj.split
    half = DOOR_WIDTH / 2.0
    lo, hi = split.lo + DOOR_MARGIN + half, split.hi - DOOR_MARGIN - half
    hi = max(hi, lo)  # an edge exactly door-sized leaves lo > hi by rounding
    along = round(_snap(float(rng.uniform(lo, hi)), 0.05), 3)
    along = min(max(along, lo), hi)
    centre = (along, split.fixed) if split.along_x else (split.fixed, along)
    return Door(centre, DOOR_WIDTH, split.along_x, (rooms[adj.a].name, rooms[adj.b].name))


def _walls(bounds: Rect, splits: list[_Split], doors: tuple[Door, ...]) -> tuple[Wall, ...]:
    x0, y0, x1, y1 = bounds
    lines = [
        _Split(True, y0, x0, x1),
        _Split(True, y1, x0, x1),
        _Split(False, x0, y0, y1),
        _Split(False, x1, y0, y1),
        *splits,
    ]
    walls: list[Wall] = []
    for line in lines:
        gaps = sorted(_door_gap(d) for d in doors if _door_on(d, line))
        start = (line.lo, line.fixed) if line.along_x else (line.fixed, line.lo)
        end = (line.hi, line.fixed) if line.along_x else (line.fixed, line.hi)
        walls.append(Wall(start, end, tuple(gaps)))
    return tuple(walls)


def _door_gap(door: Door) -> tuple[float, float]:
    along = door.center[0] if door.along_x else door.center[1]
    return (round(along - door.width / 2.0, 3), round(along + door.width / 2.0, 3))


def _door_on(door: Door, line: _Split) -> bool:
    along, fixed = door.center if door.along_x else (door.center[1], door.center[0])
    return door.along_x == line.along_x and abs(fixed - line.fixed) < 1e-6 and line.lo < along < line.hi
