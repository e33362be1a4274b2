"""Face colours of a mesh: its own (vertex colours or texture), or another mesh's at the
closest point (an appearance mesh whose triangles differ from the semantic mesh's).

HM3D's ``<id>.glb`` (textured) and ``<id>.semantic.glb`` (coloured per instance) share a
frame but not a triangle list, so each semantic face takes the appearance colour at the
point of the appearance mesh closest to the face's centroid (open3d's
``RaycastingScene.compute_closest_points``: the closest triangle and its barycentric
``(u, v)``, point = (1 - u - v) a + u b + v c).
"""

from __future__ import annotations

import numpy as np
import open3d as o3d
from numpy.typing import NDArray


def has_colours(mesh: o3d.geometry.TriangleMesh) -> bool:
    """Whether the mesh has vertex colours or a texture with pixels to read."""
    return mesh.has_vertex_colors() or bool(_textures(mesh))


def _textures(mesh: o3d.geometry.TriangleMesh) -> list[NDArray[np.uint8]]:
    if not mesh.has_triangle_uvs():
        return []
    images = [np.asarray(t) for t in mesh.textures]
    return images if any(i.ndim == 3 and i.size for i in images) else []


def _to_uint8(colours: NDArray[np.float64]) -> NDArray[np.uint8]:
    return np.asarray(np.clip(np.round(colours * 255.0), 0, 255).astype(np.uint8))


def _sample(image: NDArray[np.uint8], uv: NDArray[np.float64]) -> NDArray[np.uint8]:
    """Nearest-texel colours at texture coordinates (wrapped into [0, 1))."""
    h, w = image.shape[:2]
    col = np.clip((uv[:, 0] % 1.0 * w).astype(int), 0, w - 1)
    row = np.clip((uv[:, 1] % 1.0 * h).astype(int), 0, h - 1)
    return np.asarray(image[row, col, :3].astype(np.uint8))


def colours_at(
    mesh: o3d.geometry.TriangleMesh, faces: NDArray[np.int64], bary: NDArray[np.float64]
) -> NDArray[np.uint8]:
    """The mesh's colour at barycentric points ``bary`` (N x 3) of ``faces`` (N)."""
    tris = np.asarray(mesh.triangles)[faces]
    if mesh.has_vertex_colors():
        vc = np.asarray(mesh.vertex_colors)
        return _to_uint8(np.einsum("nk,nkc->nc", bary, vc[tris]))
    images = _textures(mesh)
    out = np.zeros((len(faces), 3), dtype=np.uint8)
    if not images:
        return out
    uvs = np.asarray(mesh.triangle_uvs).reshape(-1, 3, 2)[faces]
    uv = np.einsum("nk,nkc->nc", bary, uvs)
    materials = (
        np.asarray(mesh.triangle_material_ids)[faces]
        if mesh.has_triangle_material_ids()
        else np.zeros(len(faces), dtype=np.int64)
    )
    for mat, image in enumerate(images):
        pick = materials == mat
        if image.ndim == 3 and image.size and pick.any():
            out[pick] = _sample(image, uv[pick])
    return out


def own_face_colours(mesh: o3d.geometry.TriangleMesh) -> NDArray[np.uint8]:
    """Each face's colour at its centroid (vertex colours interpolated, or the texture)."""
    count = len(mesh.triangles)
    return colours_at(mesh, np.arange(count), np.full((count, 3), 1.0 / 3.0))


def transferred_colours(
    look: o3d.geometry.TriangleMesh, points: NDArray[np.float64], chunk: int = 200_000
) -> NDArray[np.uint8]:
    """The appearance mesh ``look``'s colour at its point closest to each of ``points``
    (given in ``look``'s own frame)."""
    caster = o3d.t.geometry.RaycastingScene()
    caster.add_triangles(
        o3d.core.Tensor.from_numpy(np.asarray(look.vertices, dtype=np.float32)),
        o3d.core.Tensor.from_numpy(np.asarray(look.triangles, dtype=np.uint32)),
    )
    out = np.zeros((len(points), 3), dtype=np.uint8)
    for start in range(0, len(points), chunk):
        query = np.ascontiguousarray(points[start : start + chunk], dtype=np.float32)
        found = caster.compute_closest_points(o3d.core.Tensor.from_numpy(query), nthreads=1)
        faces = found["primitive_ids"].numpy().astype(np.int64)
        u, v = found["primitive_uvs"].numpy().astype(np.float64).T
        bary = np.stack([1.0 - u - v, u, v], axis=1)
        out[start : start + chunk] = colours_at(look, faces, bary)
    return out
