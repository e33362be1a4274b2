"""Scene model: rooms, walls with door gaps, doors and objects, as frozen dataclasses.

Everything is in the world frame of :mod:`commcp_runtime.geometry` (metres, z up, floor at
z = 0). Rooms are axis-aligned rectangles whose edges lie on wall centre lines; walls are
axis-aligned segments of thickness :data:`WALL_THICKNESS` with door gaps cut out of them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

WALL_THICKNESS = 0.1
WALL_HEIGHT = 2.5
DOOR_HEIGHT = 2.1

Rect = tuple[float, float, float, float]  # x0, y0, x1, y1 with x0 < x1, y0 < y1
XY = tuple[float, float]
XYZ = tuple[float, float, float]


@dataclass(frozen=True)
class Room:
    """A rectangular room; ``name`` is unique in the scene ("bedroom 2")."""

    name: str
    room_type: str
    rect: Rect

    @property
    def area_m2(self) -> float:
        x0, y0, x1, y1 = self.rect
        return (x1 - x0) * (y1 - y0)

    @property
    def polygon(self) -> tuple[XY, ...]:
        """Corners counter-clockwise from (x0, y0)."""
        x0, y0, x1, y1 = self.rect
        return ((x0, y0), (x1, y0), (x1, y1), (x0, y1))

    def contains(self, x: float, y: float) -> bool:
        x0, y0, x1, y1 = self.rect
        return x0 <= x <= x1 and y0 <= y <= y1


@dataclass(frozen=True)
class Wall:
    """An axis-aligned wall from ``start`` to ``end`` (start < end along its axis).

    ``gaps`` are door openings as (from, to) coordinates along the wall's axis (x for a
    wall running along x, y otherwise), sorted and inside the wall.
    """

    start: XY
    end: XY
    gaps: tuple[tuple[float, float], ...] = ()

    @property
    def along_x(self) -> bool:
        return self.start[1] == self.end[1]

    def solid_pieces(self) -> tuple[tuple[XY, XY], ...]:
        """The wall's solid segments (start, end) between its door gaps."""
        axis = 0 if self.along_x else 1
        fixed = self.start[1 - axis]
        pieces: list[tuple[XY, XY]] = []
        cursor = self.start[axis]
        for lo, hi in (*self.gaps, (self.end[axis], self.end[axis])):
            if lo > cursor:
                pieces.append((_point(axis, cursor, fixed), _point(axis, lo, fixed)))
            cursor = hi
        return tuple(pieces)


def _point(axis: int, along: float, fixed: float) -> XY:
    return (along, fixed) if axis == 0 else (fixed, along)


@dataclass(frozen=True)
class Door:
    """An open doorway of ``width`` centred at ``center`` in a wall, joining two rooms."""

    center: XY
    width: float
    along_x: bool
    rooms: tuple[str, str]
    state: str = "open"


@dataclass(frozen=True)
class SceneObject:
    """A furniture piece or small object, an oriented box standing upright.

    ``yaw`` turns the object's x axis (its width) from the world +x axis; ``host`` is the
    instance id of the furniture a small object stands on or beside (0 for none).
    """

    instance_id: int
    category: str
    colour: str
    rgb: tuple[int, int, int]
    position: XYZ  # box centre
    size: XYZ  # width, depth, height
    yaw: float
    room: str
    state: str = ""
    host: int = 0

    def footprint(self) -> tuple[XY, ...]:
        """The box's four floor corners, counter-clockwise."""
        cx, cy, _ = self.position
        hw, hd = self.size[0] / 2.0, self.size[1] / 2.0
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        local = ((-hw, -hd), (hw, -hd), (hw, hd), (-hw, hd))
        return tuple((cx + c * u - s * v, cy + s * u + c * v) for u, v in local)

    @property
    def on_floor(self) -> bool:
        """Whether the object stands on the floor (furniture, mats, baskets)."""
        return abs(self.position[2] - self.size[2] / 2.0) < 1e-6


@dataclass(frozen=True)
class Scene:
    """A whole household: the generator's output and the sim host's world."""

    scene_id: str
    seed: int
    bounds: Rect
    rooms: tuple[Room, ...]
    walls: tuple[Wall, ...]
    doors: tuple[Door, ...]
    objects: tuple[SceneObject, ...]
    wall_height: float = WALL_HEIGHT

    @property
    def area_m2(self) -> float:
        """Floor area (sum of the room rectangles, which tile the bounds)."""
        return round(sum(r.area_m2 for r in self.rooms), 3)

    @property
    def size_class(self) -> str:
        """The paper's scene-size bucket: "small" (<150), "medium" (<250) or "large"."""
        area = self.area_m2
        return "small" if area < 150.0 else "medium" if area < 250.0 else "large"

    def room_at(self, x: float, y: float) -> Room | None:
        return next((r for r in self.rooms if r.contains(x, y)), None)

    def object(self, instance_id: int) -> SceneObject:
        for obj in self.objects:
            if obj.instance_id == instance_id:
                return obj
        raise KeyError(f"no object with instance id {instance_id} in {self.scene_id}")
