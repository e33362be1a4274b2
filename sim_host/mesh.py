"""Mesh scenes (glb, gltf, ply, obj) with per-object semantic labels, e.g. HM3D's.

A mesh whose faces are coloured per object instance (HM3D's ``<id>.semantic.glb``, by
vertex colour or texture) plus an annotation file (``<id>.semantic.txt``: a first line
``HM3D Semantic Annotations``, then ``<instance id>,<6 hex digits>,"<category>",<region>``)
and, where there is one, an appearance mesh (``<id>.glb`` or ``<id>.basis.glb``) becomes a
:class:`MeshScene`:

- its :class:`~sim_host.triangles.Triangles`: the semantic mesh's faces, z up; per face the
  instance id (through its semantic colour; 0 for unlabelled faces and for structure), the
  surface kind (floor, wall, object) and the appearance colour at the face's closest point
  on the appearance mesh (:mod:`sim_host.appearance`), or, with no appearance mesh, its
  semantic colour (``colour_source`` says which);
- a :class:`~sim_host.world.model.Scene`: one :class:`SceneObject` per annotated instance
  that owns triangles and is an object (structure, :func:`sim_host.hm3d.is_structural`,
  and placeholder labels are not): category through :func:`household.canonical_category`,
  position and size its axis-aligned bounding box (yaw 0), colour the household colour
  nearest its faces' area-weighted mean appearance colour, room ``"region <id>"``; one
  :class:`Room` (type ``"region"``) per region of ``semantic.txt``, its rectangle the xy
  bounds of that region's objects and floors (walls, often shared by two regions, are left
  out). No walls, no doors.

Conventions: HM3D / glTF are y-up; ``up="y"`` (default) turns them into the project's
z-up frame, ``(x, y, z) -> (x, -z, y)``; ``up="z"`` leaves vertices as they are.
Not supported: several storeys (only the lowest floor is navigable), Habitat's
``.navmesh``, region types (HM3D does not name them), doors and their states, Basis
Universal textures (a ``.basis.glb`` whose textures Open3D cannot decode gives no
colours: the semantic colours are used and the log says so).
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
from commcp_runtime.inputs import read_text_file
from sim_host import appearance, hm3d
from sim_host.hm3d import MESH_SUFFIXES
from sim_host.hm3d import hm3d_paths as hm3d_paths
from sim_host.hm3d import mesh_paths as mesh_paths
from sim_host.mesh_space import floor_height
from sim_host.triangles import SURFACE_FLOOR, SURFACE_OBJECT, SURFACE_WALL, Triangles
from sim_host.world.model import Room, Scene, SceneObject

HM3D_HEADER = "HM3D Semantic Annotations"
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
    """A loaded mesh scene: the world model and the triangles it renders and navigates."""

    scene: Scene
    mesh: Triangles
    colour_source: str  # "appearance mesh <file>" or "semantic colours (...)"
    structural: tuple[int, ...]  # annotated instances that are structure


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
    """Each semantic face's 8-bit colour: its first vertex's colour (exact: no blending of
    two instances' colours), or the texture at its centroid."""
    if mesh.has_vertex_colors():
        colours = np.asarray(mesh.vertex_colors)[np.asarray(mesh.triangles)[:, 0]]
        rgb: NDArray[np.uint8] = np.clip(np.round(colours * 255.0), 0, 255).astype(np.uint8)
        return rgb
    if appearance.has_colours(mesh):
        return appearance.own_face_colours(mesh)
    raise CommCPError(f"{where}: the mesh has neither vertex colours nor a texture")


def _z_up(vertices: NDArray[np.float64], up: str) -> NDArray[np.float32]:
    if up == "z":
        return vertices.astype(np.float32)
    if up == "y":
        return np.stack([vertices[:, 0], -vertices[:, 2], vertices[:, 1]], axis=1).astype(np.float32)
    raise CommCPError(f"up axis must be 'y' or 'z', got {up!r}")


def _rgb_of(mean: NDArray[np.float64]) -> tuple[int, int, int]:
    r, g, b = (int(v) for v in np.clip(np.round(mean), 0, 255))
    return (r, g, b)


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
    """Load a semantic mesh, its annotations (default: the mesh path with its last suffix
    replaced by ``.txt``, so ``x.semantic.glb`` -> ``x.semantic.txt``) and an appearance
    mesh (default: ``x.glb`` or ``x.basis.glb`` beside it, if one exists)."""
    path = Path(mesh_path)
    notes = read_annotations(Path(annotations) if annotations else path.with_suffix(".txt"))
    mesh = _read_mesh(path)
    raw = np.asarray(mesh.vertices, dtype=np.float64)
    vertices = _z_up(raw, up)
    triangles = np.asarray(mesh.triangles).astype(np.uint32)
    semantic_rgb = _triangle_colours(mesh, path)
    instance = _instances(semantic_rgb, notes)
    look_path = Path(appearance) if appearance is not None else hm3d.appearance_path(path)
    rgb, source = _appearance(look_path, raw[triangles].mean(axis=1), semantic_rgb)
    by_id = {n.instance_id: n for n in notes}
    structural = sorted(i for i, n in by_id.items() if hm3d.is_structural(n.category))
    floorish = {i for i in structural if hm3d.is_floor_like(by_id[i].category)}
    dropped = set(structural) | {i for i, n in by_id.items() if hm3d.is_placeholder(n.category)}
    full = Triangles(vertices, triangles, instance, np.zeros(len(triangles), np.int8), rgb)
    surface = _surfaces(full, instance, dropped, floorish)
    kept = np.where(np.isin(instance, sorted(dropped)), 0, instance).astype(np.int32)
    tris = Triangles(vertices, triangles, kept, surface, rgb)
    scene = _scene(scene_id or path.name.split(".")[0], tris, instance, dropped, floorish, notes)
    return MeshScene(scene, tris, source, tuple(structural))


def _appearance(
    look_path: Path | None, centroids: NDArray[np.float64], semantic_rgb: NDArray[np.uint8]
) -> tuple[NDArray[np.uint8], str]:
    """Face colours from the appearance mesh at each face centroid's closest point (in the
    files' shared frame), or the semantic colours when there is none to read."""
    if look_path is None:
        return semantic_rgb, "semantic colours (no appearance mesh <id>.glb / <id>.basis.glb beside the semantic mesh)"
    look = _read_mesh(look_path)
    if not appearance.has_colours(look):
        return semantic_rgb, f"semantic colours ({look_path.name} has no vertex colours or texture Open3D can read)"
    return appearance.transferred_colours(look, centroids), f"appearance mesh {look_path.name}"


def _surfaces(
    mesh: Triangles, instance: NDArray[np.int32], structural: set[int], floorish: set[int]
) -> NDArray[np.int8]:
    """Surface kind per face: objects; structure as floor or wall; unlabelled faces by
    their geometry (upward at the floor height: floor; else wall)."""
    floor_z = floor_height(mesh)
    normals_z = mesh.unit_normals()[:, 2]
    heights = mesh.vertices[mesh.triangles][:, :, 2].mean(axis=1) - floor_z
    geometric = np.where((np.abs(normals_z) > 0.9) & (np.abs(heights) < 0.1), SURFACE_FLOOR, SURFACE_WALL)
    out = np.where(instance > 0, SURFACE_OBJECT, geometric).astype(np.int8)
    out[np.isin(instance, sorted(structural))] = SURFACE_WALL
    out[np.isin(instance, sorted(floorish))] = SURFACE_FLOOR
    return out


def _scene(
    scene_id: str,
    mesh: Triangles,
    instance: NDArray[np.int32],
    dropped: set[int],
    floors: set[int],
    notes: list[Annotation],
) -> Scene:
    points_of = mesh.vertices[mesh.triangles].astype(np.float64)  # T x 3 x 3
    areas = mesh.areas()
    objects: list[SceneObject] = []
    regions: dict[str, tuple[NDArray[np.float64], NDArray[np.float64]]] = {}
    for note in notes:
        faces = np.flatnonzero(instance == note.instance_id)
        if len(faces) == 0:
            continue
        points = points_of[faces].reshape(-1, 3)
        lo, hi = points.min(axis=0), points.max(axis=0)
        if note.instance_id in dropped and note.instance_id not in floors:
            continue  # walls and the like may be shared by regions: they do not bound one
        room = f"region {note.region}"
        rlo, rhi = regions.get(room, (lo, hi))
        regions[room] = (np.minimum(rlo, lo), np.maximum(rhi, hi))
        if note.instance_id not in dropped:
            objects.append(_object(note, mesh.rgb[faces], areas[faces], lo, hi))
    lo, hi = mesh.vertices.min(axis=0), mesh.vertices.max(axis=0)
    rooms = tuple(
        Room(name, "region", (float(a[0]), float(a[1]), float(b[0]), float(b[1])))
        for name, (a, b) in sorted(regions.items())
        if b[0] > a[0] and b[1] > a[1]
    )
    bounds = (float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1]))
    return Scene(scene_id, 0, bounds, rooms, (), (), tuple(objects), wall_height=float(hi[2] - lo[2]))


def _object(
    note: Annotation,
    rgb: NDArray[np.uint8],
    areas: NDArray[np.float64],
    lo: NDArray[np.float64],
    hi: NDArray[np.float64],
) -> SceneObject:
    """An annotated instance's object: its faces' bounding box, colour from their
    area-weighted mean colour."""
    weight = areas if areas.sum() > 0 else np.ones(len(areas))
    mean_rgb = (rgb.astype(np.float64) * weight[:, None]).sum(axis=0) / weight.sum()
    centre, size = (lo + hi) / 2.0, np.maximum(hi - lo, 1e-3)
    return SceneObject(
        instance_id=note.instance_id,
        category=hh.canonical_category(note.category),
        colour=nearest_colour(mean_rgb),
        rgb=_rgb_of(mean_rgb),
        position=(float(centre[0]), float(centre[1]), float(centre[2])),
        size=(float(size[0]), float(size[1]), float(size[2])),
        yaw=0.0,
        room=f"region {note.region}",
    )
