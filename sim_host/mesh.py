"""Mesh scenes (glb, gltf, ply, obj) with per-object semantic labels, e.g. HM3D's.

A mesh whose faces are coloured per object instance (HM3D's ``<id>.semantic.glb``, by
vertex colour or texture) plus an annotation file (``<id>.semantic.txt``: a first line
``HM3D Semantic Annotations``, then ``<instance id>,<6 hex digits>,"<category>",<region>``)
becomes:

- a :class:`~sim_host.world.model.Scene`: one :class:`SceneObject` per annotated instance
  that owns triangles — category through :func:`household.canonical_category`, position
  and size its axis-aligned bounding box (yaw 0), colour the household colour nearest the
  mean face colour, room ``"region <id>"``; one :class:`Room` (type ``"region"``) per
  region, its rectangle the region's objects' xy bounds. No walls, no doors.
- per-triangle instance ids and colours, for :class:`MeshRenderer`, which raycasts the
  real triangles through :class:`~sim_host.render.SceneRenderer`'s ``render``.
- free space for :class:`MeshNavGrid` (a :class:`~sim_host.navigation.NavGrid`): cells
  covered by the floor (faces with upward normals at the lowest floor height) and clear of
  any surface between ``step_m`` above the floor and ``clearance_m``, inflated by the robot
  radius.

Conventions: HM3D / glTF are y-up; ``up="y"`` (default) turns them into the project's
z-up frame, ``(x, y, z) -> (x, -z, y)``; ``up="z"`` leaves vertices as they are.
Not supported: face colours of an appearance mesh (``.basis.glb``: colours and colour
names come from the semantic mesh, pass ``appearance`` with the same triangles to use
another), several storeys (only the lowest floor is navigable), Habitat's ``.navmesh``,
region types (HM3D does not name them), doors and their states.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import open3d as o3d
from numpy.typing import NDArray

from commcp_runtime import household as hh
from commcp_runtime.errors import CommCPError
from commcp_runtime.grid import GridSpec
from commcp_runtime.inputs import read_text_file
from sim_host import render
from sim_host.navigation import NavGrid
from sim_host.world import grid
from sim_host.world.model import Room, Scene, SceneObject

HM3D_HEADER = "HM3D Semantic Annotations"
MESH_SUFFIXES = (".glb", ".gltf", ".ply", ".obj")
_FLOOR_CATEGORIES = frozenset({"floor", "rug", "carpet", "floor mat"})
_WALL_CATEGORIES = frozenset({"wall", "ceiling", "door", "window", "doorway", "column"})
_COLOUR_NAMES = tuple(hh.COLOURS)
_COLOUR_RGB = np.array([hh.COLOURS[c] for c in _COLOUR_NAMES], dtype=np.float64)


@dataclass(frozen=True)
class Annotation:
    """One line of a semantic annotation file."""

    instance_id: int
    rgb: tuple[int, int, int]
    category: str
    region: int


@dataclass(frozen=True)
class MeshScene:
    """A loaded mesh scene: world model plus the triangles the renderer casts against."""

    scene: Scene
    vertices: NDArray[np.float32]  # V x 3, z up
    triangles: NDArray[np.int32]  # T x 3
    triangle_instance: NDArray[np.int32]  # T, 0 for unlabelled faces
    triangle_rgb: NDArray[np.uint8]  # T x 3, the faces' own colours
    floor_z: float


def read_annotations(path: str | Path) -> list[Annotation]:
    """Parse an HM3D ``semantic.txt``; CommCPError naming file and line on bad input."""
    lines = read_text_file(path, "annotation").splitlines()
    if not lines or lines[0].strip() != HM3D_HEADER:
        raise CommCPError(f"{path}: first line must be {HM3D_HEADER!r}")
    out = [_annotation(row, f"{path}:{i + 2}") for i, row in enumerate(csv.reader(lines[1:])) if row]
    ids = [a.instance_id for a in out]
    if len(set(ids)) != len(ids) or len({a.rgb for a in out}) != len(out):
        raise CommCPError(f"{path}: instance ids and colours must be unique")
    return out


def _annotation(row: list[str], where: str) -> Annotation:
    if len(row) != 4:
        raise CommCPError(f'{where}: expected id,colour,"category",region, got {row}')
    ident, colour, category, region = (field.strip() for field in row)
    try:
        rgb = bytes.fromhex(colour)
        instance_id, region_id = int(ident), int(region)
    except ValueError:
        raise CommCPError(f"{where}: bad id, colour or region in {row}") from None
    if len(rgb) != 3 or not 1 <= instance_id < 2**31 or not category:
        raise CommCPError(f"{where}: need an id >= 1, 6 hex digits and a category: {row}")
    return Annotation(instance_id, (rgb[0], rgb[1], rgb[2]), category, region_id)


def _read_mesh(path: Path) -> o3d.geometry.TriangleMesh:
    if path.suffix.lower() not in MESH_SUFFIXES:
        raise CommCPError(f"{path}: unsupported mesh format ({', '.join(MESH_SUFFIXES)})")
    if not path.is_file():
        raise CommCPError(f"{path}: no such mesh file")
    # Open3D prints its own warning for an unreadable file; the error below says it in one line.
    with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
        mesh = o3d.io.read_triangle_mesh(path)
    if len(mesh.triangles) == 0:
        raise CommCPError(f"{path}: not a mesh file Open3D can read, or it has no triangles")
    return mesh


def _triangle_colours(mesh: o3d.geometry.TriangleMesh, where: Path) -> NDArray[np.uint8]:
    """Each face's 8-bit colour: its first vertex's colour, or the texture at its centroid."""
    tris = np.asarray(mesh.triangles)
    if mesh.has_vertex_colors():
        colours = np.asarray(mesh.vertex_colors)[tris[:, 0]]
        rgb: NDArray[np.uint8] = np.clip(np.round(colours * 255.0), 0, 255).astype(np.uint8)
        return rgb
    if mesh.has_triangle_uvs() and len(mesh.textures) > 0:
        uv = np.asarray(mesh.triangle_uvs).reshape(-1, 3, 2).mean(axis=1)
        ids = (
            np.asarray(mesh.triangle_material_ids)
            if mesh.has_triangle_material_ids()
            else np.zeros(len(tris), dtype=np.int64)
        )
        out = np.zeros((len(tris), 3), dtype=np.uint8)
        for mat, texture in enumerate(mesh.textures):
            image = np.asarray(texture)
            pick = ids == mat
            if image.ndim == 3 and image.size and pick.any():
                h, w = image.shape[:2]
                col = np.clip((uv[pick, 0] % 1.0 * w).astype(int), 0, w - 1)
                row = np.clip((uv[pick, 1] % 1.0 * h).astype(int), 0, h - 1)
                out[pick] = image[row, col, :3]
        return out
    raise CommCPError(f"{where}: the mesh has neither vertex colours nor a texture")


def _z_up(vertices: NDArray[np.float64], up: str) -> NDArray[np.float32]:
    if up == "z":
        return vertices.astype(np.float32)
    if up == "y":
        return np.stack([vertices[:, 0], -vertices[:, 2], vertices[:, 1]], axis=1).astype(np.float32)
    raise CommCPError(f"up axis must be 'y' or 'z', got {up!r}")


def nearest_colour(rgb: NDArray[np.float64]) -> str:
    """The household colour name nearest (RGB distance) to ``rgb``."""
    return _COLOUR_NAMES[int(np.argmin(((_COLOUR_RGB - rgb) ** 2).sum(axis=1)))]


def _instances(face_rgb: NDArray[np.uint8], notes: list[Annotation]) -> NDArray[np.int32]:
    """Instance id per face through its semantic colour (0 when no annotation has it)."""
    key = face_rgb.astype(np.int64) @ np.array([65536, 256, 1])
    table = {a.rgb[0] * 65536 + a.rgb[1] * 256 + a.rgb[2]: a.instance_id for a in notes}
    uniq, inverse = np.unique(key, return_inverse=True)
    ids = np.array([table.get(int(k), 0) for k in uniq], dtype=np.int32)
    return ids[inverse.reshape(-1)]


def load_mesh_scene(
    mesh_path: str | Path,
    annotations: str | Path | None = None,
    *,
    up: str = "y",
    appearance: str | Path | None = None,
    scene_id: str = "",
) -> MeshScene:
    """Load a semantic mesh and its annotations (default: the mesh path with its last
    suffix replaced by ``.txt``, so ``x.semantic.glb`` -> ``x.semantic.txt``)."""
    path = Path(mesh_path)
    notes_path = Path(annotations) if annotations else path.with_suffix(".txt")
    notes = read_annotations(notes_path)
    mesh = _read_mesh(path)
    vertices = _z_up(np.asarray(mesh.vertices, dtype=np.float64), up)
    triangles = np.asarray(mesh.triangles).astype(np.int32)
    semantic_rgb = _triangle_colours(mesh, path)
    instance = _instances(semantic_rgb, notes)
    rgb = semantic_rgb
    if appearance is not None:
        look = _read_mesh(Path(appearance))
        if len(look.triangles) != len(triangles):
            raise CommCPError(f"{appearance}: {len(look.triangles)} triangles, the semantic mesh has {len(triangles)}")
        rgb = _triangle_colours(look, Path(appearance))
    floor_z = floor_height(vertices, triangles)
    scene = _scene(scene_id or path.name.split(".")[0], vertices, triangles, instance, rgb, notes)
    return MeshScene(scene, vertices, triangles, instance, rgb, floor_z)


def _scene(
    scene_id: str,
    vertices: NDArray[np.float32],
    triangles: NDArray[np.int32],
    instance: NDArray[np.int32],
    rgb: NDArray[np.uint8],
    notes: list[Annotation],
) -> Scene:
    objects = []
    for note in notes:
        faces = np.flatnonzero(instance == note.instance_id)
        if len(faces) == 0:
            continue
        points = vertices[triangles[faces].reshape(-1)].astype(np.float64)
        lo, hi = points.min(axis=0), points.max(axis=0)
        centre, size = (lo + hi) / 2.0, hi - lo
        objects.append(
            SceneObject(
                instance_id=note.instance_id,
                category=hh.canonical_category(note.category),
                colour=nearest_colour(rgb[faces].astype(np.float64).mean(axis=0)),
                rgb=note.rgb,
                position=(float(centre[0]), float(centre[1]), float(centre[2])),
                size=(float(size[0]), float(size[1]), float(size[2])),
                yaw=0.0,
                room=f"region {note.region}",
            )
        )
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    return Scene(
        scene_id=scene_id,
        seed=0,
        bounds=(float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])),
        rooms=_regions(objects),
        walls=(),
        doors=(),
        objects=tuple(objects),
        wall_height=float(hi[2] - lo[2]),
    )


def _regions(objects: list[SceneObject]) -> tuple[Room, ...]:
    rooms = []
    for name in sorted({o.room for o in objects}):
        corners = np.array([c for o in objects if o.room == name for c in o.footprint()])
        x0, y0 = corners.min(axis=0)
        x1, y1 = corners.max(axis=0)
        if x1 > x0 and y1 > y0:
            rooms.append(Room(name, "region", (float(x0), float(y0), float(x1), float(y1))))
    return tuple(rooms)


def _normals(vertices: NDArray[np.float32], triangles: NDArray[np.int32]) -> NDArray[np.float64]:
    tri = vertices[triangles].astype(np.float64)
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    length = np.linalg.norm(cross, axis=1, keepdims=True)
    return np.asarray(cross / np.where(length > 0, length, 1.0))


def floor_height(vertices: NDArray[np.float32], triangles: NDArray[np.int32], bin_m: float = 0.05) -> float:
    """The lowest height holding at least a fifth of the largest upward-facing area."""
    tri = vertices[triangles].astype(np.float64)
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area = np.linalg.norm(cross, axis=1) / 2.0
    up = cross[:, 2] > 0.9 * np.maximum(2.0 * area, 1e-12)
    if not up.any():
        raise CommCPError("the mesh has no upward-facing (floor) triangles")
    z = tri[up, :, 2].mean(axis=1)
    bins = np.floor((z - z.min()) / bin_m).astype(int)
    weight = np.bincount(bins, weights=area[up])
    first = int(np.flatnonzero(weight >= 0.2 * weight.max())[0])
    return float(np.median(z[bins == first]))


def _surface_points(
    vertices: NDArray[np.float32], triangles: NDArray[np.int32], spacing: float
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Points on every face on a barycentric lattice no coarser than ``spacing``."""
    tri = vertices[triangles].astype(np.float64)
    edge = np.max(np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2), axis=1)
    steps = np.clip(np.ceil(edge / spacing), 1, 256).astype(int)
    points, owners = [], []
    for k in np.unique(steps):
        idx = np.flatnonzero(steps == k)
        i, j = np.meshgrid(np.arange(k + 1), np.arange(k + 1), indexing="ij")
        keep = i + j <= k
        bary = np.stack([i[keep], j[keep], k - i[keep] - j[keep]], axis=1) / k
        points.append(np.einsum("pk,tkd->tpd", bary, tri[idx]).reshape(-1, 3))
        owners.append(np.repeat(idx, len(bary)))
    return np.concatenate(points), np.concatenate(owners)


def free_space(
    mesh: MeshScene, cell: float = 0.1, robot_radius: float = 0.2, step_m: float = 0.1, clearance_m: float = 1.6
) -> tuple[GridSpec, grid.BoolGrid]:
    """Navigable cells, inflated by ``robot_radius``.

    A cell is floor when a ray cast down from ``clearance_m`` above the floor through its
    centre first meets an upward face within ``step_m`` of the floor height. Obstacles
    are cells where that ray meets anything else first (furniture, the inside of a closed
    object) and cells holding any surface point from ``step_m`` to ``clearance_m`` above
    the floor (walls and other thin vertical surfaces the ray would slip past).
    """
    spec = GridSpec.covering(mesh.scene.bounds, cell, margin=cell)
    first_floor, first_other = _downward_hits(mesh, spec, step_m, clearance_m)
    points, _ = _surface_points(mesh.vertices, mesh.triangles, cell / 2.0)
    height = points[:, 2] - mesh.floor_z
    blocked = _cells(spec, points[(height >= step_m) & (height <= clearance_m)]) | first_other
    return spec, first_floor & ~grid.inflate(blocked, robot_radius, cell)


def _downward_hits(
    mesh: MeshScene, spec: GridSpec, step_m: float, clearance_m: float
) -> tuple[grid.BoolGrid, grid.BoolGrid]:
    """Per cell: the downward ray's first hit is floor / is something else."""
    xs, ys = spec.centres()
    gx, gy = np.meshgrid(xs, ys)
    rays = np.zeros((gx.size, 6), dtype=np.float32)
    rays[:, 0], rays[:, 1] = gx.reshape(-1), gy.reshape(-1)
    rays[:, 2], rays[:, 5] = mesh.floor_z + clearance_m, -1.0
    caster = o3d.t.geometry.RaycastingScene()
    caster.add_triangles(
        o3d.core.Tensor.from_numpy(mesh.vertices), o3d.core.Tensor.from_numpy(mesh.triangles.astype(np.uint32))
    )
    hits = caster.cast_rays(o3d.core.Tensor.from_numpy(rays))
    t = hits["t_hit"].numpy().reshape(gx.shape)
    normal_z = hits["primitive_normals"].numpy()[:, 2].reshape(gx.shape)
    hit = np.isfinite(t)
    floor = hit & (np.abs(clearance_m - t) < step_m) & (normal_z > 0.9)
    return floor, hit & ~floor


def _cells(spec: GridSpec, points: NDArray[np.float64]) -> grid.BoolGrid:
    """The image-order cells holding at least one of the points."""
    out = spec.zeros_rc(np.bool_)
    cells = spec.cells_rc(points)
    ok = spec.in_bounds_rc(cells)
    out[cells[ok, 0], cells[ok, 1]] = True
    return out


class MeshNavGrid(NavGrid):
    """:class:`NavGrid` paths and moves over a mesh scene's floor-derived free space."""

    def __init__(self, mesh: MeshScene, cell: float = 0.1, robot_radius: float = 0.2) -> None:
        self.scene = mesh.scene
        self.robot_radius = robot_radius
        self.spec, self.free = free_space(mesh, cell, robot_radius)
        self._graph = self._build_graph()


class MeshRenderer(render.SceneRenderer):
    """:class:`SceneRenderer` over a mesh scene's own triangles (same ``render``)."""

    def __init__(self, mesh: MeshScene) -> None:  # the parent builds from boxes: not called
        self._raycaster = o3d.t.geometry.RaycastingScene()
        self._raycaster.add_triangles(
            o3d.core.Tensor.from_numpy(mesh.vertices), o3d.core.Tensor.from_numpy(mesh.triangles.astype(np.uint32))
        )
        self._tri_instance = np.append(mesh.triangle_instance, 0).astype(np.int32)
        self._tri_surface = np.append(_surfaces(mesh), render.SURFACE_NONE).astype(np.int8)
        normals = _normals(mesh.vertices, mesh.triangles)
        shade = render._AMBIENT + (1.0 - render._AMBIENT) * np.abs(normals @ render._LIGHT)
        lit = mesh.triangle_rgb.astype(np.float64) * shade[:, None]
        self._tri_rgb = np.clip(np.round(np.vstack([lit, np.zeros((1, 3))])), 0, 255).astype(np.uint8)
        self._miss_row = len(mesh.triangles)
        self.triangle_count = len(mesh.triangles)
        self._plane_n, self._plane_c = render.triangle_planes(mesh.vertices, mesh.triangles)


def _surfaces(mesh: MeshScene) -> NDArray[np.int8]:
    """Surface kind per face: labelled objects, their floors / walls, or by the geometry."""
    normals_z = _normals(mesh.vertices, mesh.triangles)[:, 2]
    heights = mesh.vertices[mesh.triangles][:, :, 2].mean(axis=1) - mesh.floor_z
    geometric = np.where((normals_z > 0.9) & (np.abs(heights) < 0.1), render.SURFACE_FLOOR, render.SURFACE_WALL)
    top = max([0, *(o.instance_id for o in mesh.scene.objects)])
    kinds = np.full(top + 1, -1, dtype=np.int8)  # -1: unlabelled, keep the geometric kind
    for obj in mesh.scene.objects:
        kinds[obj.instance_id] = (
            render.SURFACE_FLOOR
            if obj.category in _FLOOR_CATEGORIES
            else render.SURFACE_WALL
            if obj.category in _WALL_CATEGORIES
            else render.SURFACE_OBJECT
        )
    labelled = kinds[np.clip(mesh.triangle_instance, 0, top)]
    return np.where(labelled >= 0, labelled, geometric).astype(np.int8)


def hm3d_paths(scene_dir: str | Path) -> tuple[Path, Path]:
    """``(<id>.semantic.glb, <id>.semantic.txt)`` of an HM3D scene directory."""
    folder = Path(scene_dir)
    found = sorted(folder.glob("*.semantic.glb"))
    if len(found) != 1:
        raise CommCPError(f"{folder}: expected one *.semantic.glb, found {len(found)}")
    txt = found[0].with_suffix(".txt")
    if not txt.is_file():
        raise CommCPError(f"{folder}: {txt.name} is missing")
    return found[0], txt
