"""An HM3D-layout scene directory written here with open3d, as a tool other than this
project's would: ``<id>.semantic.glb`` (faces coloured per instance), ``<id>.semantic.txt``
and an appearance mesh ``<id>.basis.glb`` with other triangles (each box subdivided) and
other colours (vertex colours). y-up on disk, like HM3D.

The house, z up: an 8 x 6 m floor inside four walls, a 4.2 m wall turned 45° in the
middle (from (2.5, 1.5) to (5.5, 4.5): its bounding box is a 3 x 3 m block), a table
behind it, a sofa, chairs, a bed and other furniture in two regions, and a door frame.
"""

from __future__ import annotations

import json
import math
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import open3d as o3d

from sim_host.mesh import HM3D_HEADER

SCENE_ID = "TEST0rotwall"
FLOOR = (0.0, 0.0, 8.0, 6.0)
WALL_T = 0.1
ROT_WALL = ((2.5, 1.5), (5.5, 4.5))  # its centre line, 45°
ROT_WALL_HALF_T = 0.1  # half-thickness of the rotated wall (0.2 m thick)


@dataclass(frozen=True)
class Part:
    instance: int
    category: str
    region: int
    lo: tuple[float, float, float]
    hi: tuple[float, float, float]
    appearance: tuple[int, int, int]  # the colour of the appearance mesh
    yaw: float = 0.0


def parts() -> list[Part]:
    x0, y0, x1, y1 = FLOOR
    (ax, ay), (bx, by) = ROT_WALL
    length = math.hypot(bx - ax, by - ay)
    cx, cy = (ax + bx) / 2, (ay + by) / 2
    grey, white = (128, 128, 128), (235, 235, 230)
    return [
        Part(1, "floor", 0, (x0, y0, -0.05), (x1, y1, 0.0), (160, 140, 115)),
        Part(2, "wall", 0, (x0, y0, 0.0), (x1, y0 + WALL_T, 2.5), white),
        Part(3, "wall", 0, (x0, y1 - WALL_T, 0.0), (x1, y1, 2.5), white),
        Part(4, "wall", 1, (x0, y0, 0.0), (x0 + WALL_T, y1, 2.5), white),
        Part(5, "wall", 1, (x1 - WALL_T, y0, 0.0), (x1, y1, 2.5), white),
        Part(
            6,
            "wall",
            0,
            (cx - length / 2, cy - ROT_WALL_HALF_T, 0.0),
            (cx + length / 2, cy + ROT_WALL_HALF_T, 2.5),
            white,
            yaw=math.pi / 4,
        ),
        Part(7, "door frame", 1, (7.3, 0.1, 0.0), (7.9, 0.2, 2.1), grey),
        Part(10, "couch", 0, (0.6, 0.4, 0.0), (2.4, 1.3, 0.8), (40, 160, 60)),  # green in the appearance
        Part(11, "table", 1, (5.6, 1.0, 0.0), (6.8, 1.9, 0.75), (120, 70, 30)),  # behind the rotated wall
        Part(12, "chair", 1, (6.9, 1.1, 0.0), (7.4, 1.6, 0.9), (30, 30, 32)),
        Part(13, "chair", 1, (5.0, 0.5, 0.0), (5.4, 0.9, 0.9), (30, 30, 32)),
        Part(14, "bed", 0, (0.4, 3.6, 0.0), (2.4, 5.6, 0.6), (45, 80, 180)),
        Part(15, "tv stand", 0, (3.0, 5.3, 0.0), (4.4, 5.8, 0.5), (30, 30, 32)),
        Part(16, "Refrigerator", 1, (7.0, 4.6, 0.0), (7.8, 5.6, 1.8), (235, 235, 230)),
        Part(17, "armchair", 0, (0.5, 2.0, 0.0), (1.3, 2.8, 0.9), (190, 40, 40)),
        Part(18, "bookshelf", 1, (6.2, 5.5, 0.0), (6.9, 5.85, 1.9), (120, 70, 30)),
        Part(19, "plant", 0, (3.0, 0.3, 0.0), (3.4, 0.7, 1.0), (40, 160, 60)),
        Part(20, "dresser", 0, (2.6, 3.5, 0.0), (3.1, 4.1, 1.0), (235, 235, 230)),
        Part(21, "desk", 1, (4.6, 0.2, 0.0), (4.95, 1.4, 0.75), (128, 128, 128)),
        Part(22, "chair", 0, (1.6, 2.1, 0.0), (2.0, 2.5, 0.9), (190, 40, 40)),
        Part(23, "pillow", 0, (1.0, 0.6, 0.8), (1.4, 0.9, 0.95), (230, 200, 40)),
    ]


def semantic_colour(instance: int) -> tuple[int, int, int]:
    """A per-instance colour unrelated to the appearance (as HM3D's are)."""
    rng = np.random.default_rng(instance)
    r, g, b = (int(v) for v in rng.integers(0, 256, 3))
    return (r, g, b)


def _box(part: Part, rgb: tuple[int, int, int], subdivide: int = 0) -> o3d.geometry.TriangleMesh:
    size = np.subtract(part.hi, part.lo)
    box = o3d.geometry.TriangleMesh.create_box(*size)
    box.translate(-size / 2)
    if part.yaw:
        box.rotate(o3d.geometry.get_rotation_matrix_from_xyz((0.0, 0.0, part.yaw)), center=(0, 0, 0))
    box.translate(np.add(part.lo, part.hi) / 2)
    if subdivide:
        box = box.subdivide_midpoint(subdivide)
    box.paint_uniform_color(np.array(rgb) / 255.0)
    return box


def z_up_meshes(drop: frozenset[int] = frozenset()) -> tuple[o3d.geometry.TriangleMesh, o3d.geometry.TriangleMesh]:
    """(semantic, appearance) meshes in the z-up frame, without the instances in ``drop``."""
    semantic, look = o3d.geometry.TriangleMesh(), o3d.geometry.TriangleMesh()
    for part in (p for p in parts() if p.instance not in drop):
        semantic += _box(part, semantic_colour(part.instance))
        look += _box(part, part.appearance, subdivide=1)
    return semantic, look


def to_y_up(mesh: o3d.geometry.TriangleMesh) -> o3d.geometry.TriangleMesh:
    """z-up (x, y, z) -> y-up (x, z, -y), the inverse of the loader's turn."""
    v = np.asarray(mesh.vertices)
    out = o3d.geometry.TriangleMesh(mesh)
    out.vertices = o3d.utility.Vector3dVector(np.stack([v[:, 0], v[:, 2], -v[:, 1]], axis=1))
    return out


def write_glb(path: Path, mesh: o3d.geometry.TriangleMesh) -> None:
    """A minimal binary glTF (positions, vertex colours, indices): open3d's glb writer
    produces files its own reader rejects."""
    pos = np.asarray(mesh.vertices, dtype=np.float32)
    col = np.asarray(mesh.vertex_colors, dtype=np.float32)
    idx = np.asarray(mesh.triangles, dtype=np.uint32).reshape(-1)
    blobs = [pos.tobytes(), col.tobytes(), idx.tobytes()]
    offsets = np.cumsum([0, *(len(b) for b in blobs)])
    views = [{"buffer": 0, "byteOffset": int(o), "byteLength": len(b)} for o, b in zip(offsets, blobs, strict=False)]
    accessors = [
        {
            "bufferView": 0,
            "componentType": 5126,
            "count": len(pos),
            "type": "VEC3",
            "min": pos.min(axis=0).tolist(),
            "max": pos.max(axis=0).tolist(),
        },
        {"bufferView": 1, "componentType": 5126, "count": len(col), "type": "VEC3"},
        {"bufferView": 2, "componentType": 5125, "count": len(idx), "type": "SCALAR"},
    ]
    doc = {
        "asset": {"version": "2.0"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0}],
        "buffers": [{"byteLength": int(offsets[-1])}],
        "bufferViews": views,
        "accessors": accessors,
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0, "COLOR_0": 1}, "indices": 2, "mode": 4}]}],
    }
    text = json.dumps(doc).encode()
    text += b" " * (-len(text) % 4)
    body = b"".join(blobs)
    body += b"\0" * (-len(body) % 4)
    chunks = struct.pack("<II", len(text), 0x4E4F534A) + text + struct.pack("<II", len(body), 0x004E4942) + body
    path.write_bytes(struct.pack("<III", 0x46546C67, 2, 12 + len(chunks)) + chunks)


def write_scene_dir(
    folder: Path,
    appearance: bool = True,
    scene_id: str = SCENE_ID,
    number: int = 42,
    drop: frozenset[int] = frozenset(),
) -> Path:
    """Write the scene directory ``folder/00042-TEST0rotwall`` and return it (``drop``: instances left out)."""
    scene_dir = folder / f"{number:05d}-{scene_id}"
    scene_dir.mkdir(parents=True, exist_ok=True)
    semantic, look = z_up_meshes(drop)
    write_glb(scene_dir / f"{scene_id}.semantic.glb", to_y_up(semantic))
    if appearance:
        write_glb(scene_dir / f"{scene_id}.basis.glb", to_y_up(look))
    lines = [HM3D_HEADER]
    for p in (p for p in parts() if p.instance not in drop):
        r, g, b = semantic_colour(p.instance)
        lines.append(f'{p.instance},{r:02X}{g:02X}{b:02X},"{p.category}",{p.region}')
    (scene_dir / f"{scene_id}.semantic.txt").write_text("\n".join(lines) + "\n")
    return scene_dir


def footprint_area(cell: float = 0.01) -> float:
    """The floor area (inside the outer walls' inner faces) left by every floor-standing
    part, on a fine lattice."""
    xs = np.arange(FLOOR[0] + cell / 2, FLOOR[2], cell)
    ys = np.arange(FLOOR[1] + cell / 2, FLOOR[3], cell)
    gx, gy = np.meshgrid(xs, ys)
    covered = np.zeros(gx.shape, dtype=bool)
    for p in parts()[1:]:
        c, s = math.cos(-p.yaw), math.sin(-p.yaw)
        mx, my = (p.lo[0] + p.hi[0]) / 2, (p.lo[1] + p.hi[1]) / 2
        u = c * (gx - mx) - s * (gy - my)
        v = s * (gx - mx) + c * (gy - my)
        covered |= (np.abs(u) <= (p.hi[0] - p.lo[0]) / 2) & (np.abs(v) <= (p.hi[1] - p.lo[1]) / 2)
    return float((~covered).sum() * cell * cell)


def obstacle_perimeter() -> float:
    return sum(2 * ((p.hi[0] - p.lo[0]) + (p.hi[1] - p.lo[1])) for p in parts()[1:])
