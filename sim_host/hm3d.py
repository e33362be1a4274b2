"""HM3D-Semantics conventions: file layout, structural categories, placeholder labels.

An HM3D-Semantics v0.2 scene directory (``00800-TEEsavR23oF/``) holds, once the
``hm3d-*-glb-v0.2`` and ``hm3d-*-semantic-annots-v0.2`` archives are unpacked into the
same tree::

    TEEsavR23oF.glb            the textured appearance mesh (glb archive)
    TEEsavR23oF.basis.glb      the same, Basis-compressed textures (habitat archive; optional)
    TEEsavR23oF.semantic.glb   the geometry coloured per object instance
    TEEsavR23oF.semantic.txt   "HM3D Semantic Annotations", then id,hex colour,"category",region

The appearance mesh and the semantic mesh share a frame but not a triangle list.
"""

from __future__ import annotations

from pathlib import Path

from commcp_runtime import household as hh
from commcp_runtime.errors import CommCPError
from commcp_runtime.inputs import read_json_file

MESH_SUFFIXES = (".glb", ".gltf", ".ply", ".obj")
MESH_SCENE_FORMAT = "commcp-mesh-scene/1"  # a benchmark's pointer to a scene directory

# Words that make an HM3D category part of the building, not an object: never a question
# subject, never listed by the semantic sensor (so never in a message); it still renders.
_STRUCTURAL_WORDS = frozenset(
    {
        "wall",
        "walls",
        "floor",
        "flooring",
        "ceiling",
        "door",
        "doorframe",
        "doorway",
        "window",
        "windowsill",
        "stair",
        "stairs",
        "staircase",
        "column",
        "pillar",
        "beam",
        "railing",
        "banister",
        "handrail",
        "baseboard",
        "skirting",
        "molding",
        "moulding",
        "trim",
        "arch",
    }
)
# Parts named by what they belong to: "door frame", "window sill", "stair rail", "wall panel".
_PART_OF = frozenset({"door", "window", "stair", "stairs", "wall", "ceiling", "floor"})
_PARTS = frozenset({"frame", "sill", "rail", "trim", "panel", "molding", "moulding", "step", "steps", "board"})
_FLOOR_WORDS = frozenset({"floor", "flooring", "rug", "carpet", "mat"})
# Labels that name no object (HM3D's placeholders): not objects either.
_PLACEHOLDERS = frozenset({"unknown", "misc", "object", "objects", "void", "stuff", "unlabeled", "unlabelled", ""})


def is_structural(category: str) -> bool:
    """Whether an annotation's category is structure (walls, floors, ceilings, doors and
    their frames, windows, stairs, columns, beams, railings, ...) or a household
    structural feature (:data:`household.STRUCTURAL_CATEGORIES`)."""
    if hh.is_structural(category):
        return True
    words = hh.normalize(category).replace("-", " ").replace("/", " ").split()
    if not words:
        return False
    return words[-1] in _STRUCTURAL_WORDS or (words[0] in _PART_OF and words[-1] in _PARTS)


def is_floor_like(category: str) -> bool:
    words = hh.normalize(category).split()
    return bool(words) and words[-1] in _FLOOR_WORDS


def is_placeholder(category: str) -> bool:
    return hh.normalize(category) in _PLACEHOLDERS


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


def mesh_paths(path: str | Path) -> tuple[Path, Path]:
    """``(mesh, annotations)`` of ``scene.path`` for a mesh scene: a mesh file with its
    ``.txt`` annotations beside it (``x.semantic.glb`` -> ``x.semantic.txt``), an HM3D
    scene directory holding one ``*.semantic.glb`` and its ``.txt``, or a benchmark's
    ``scene_k.mesh.json`` pointing at such a directory."""
    given = Path(path)
    if given.is_dir():
        return hm3d_paths(given)
    if given.name.endswith(".mesh.json"):
        return hm3d_paths(read_pointer(given))
    if not given.exists():
        raise CommCPError(f"{path}: no such mesh file or HM3D scene directory")
    if given.suffix.lower() not in MESH_SUFFIXES:
        raise CommCPError(f"{path}: not a mesh file (expected {', '.join(MESH_SUFFIXES)})")
    notes = given.with_suffix(".txt")
    if not notes.is_file():
        raise CommCPError(f"{path}: its annotation file {notes.name} is missing (expected beside the mesh)")
    return given, notes


def appearance_path(semantic_mesh: Path) -> Path | None:
    """The appearance mesh beside a semantic mesh: ``<id>.glb``, else ``<id>.basis.glb``
    (``<id>.semantic.glb`` -> ``<id>``); None when neither exists."""
    name = semantic_mesh.name
    stem = name[: -len(".semantic" + semantic_mesh.suffix)] if ".semantic." in name else None
    if not stem:
        return None
    for candidate in (f"{stem}.glb", f"{stem}.basis.glb"):
        path = semantic_mesh.with_name(candidate)
        if path.is_file() and path != semantic_mesh:
            return path
    return None


def read_pointer(path: Path) -> Path:
    """The scene directory a benchmark's ``commcp-mesh-scene/1`` pointer file names
    (relative paths are taken from the pointer's folder)."""
    data = read_json_file(path, "mesh scene pointer")
    if not isinstance(data, dict) or data.get("format") != MESH_SCENE_FORMAT:
        raise CommCPError(f"{path}: not a {MESH_SCENE_FORMAT} file")
    target = data.get("path")
    if not isinstance(target, str) or not target:
        raise CommCPError(f"{path}: path: missing or not a string")
    folder = path.parent / target
    if not folder.is_dir():
        raise CommCPError(f"{path}: its scene directory {target} does not exist")
    return folder
