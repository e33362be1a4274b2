"""The ``mesh`` world source: a mesh scene rendered from its own triangles and navigated
on a grid derived from them (:mod:`sim_host.mesh`, :mod:`sim_host.mesh_space`)."""

from __future__ import annotations

from pathlib import Path

from sim_host.hm3d import mesh_paths
from sim_host.mesh import MeshScene, load_mesh_scene
from sim_host.mesh_space import free_space
from sim_host.navigation import NavGrid
from sim_host.render import TriangleRenderer
from sim_host.sources import WorldModel


def world_of(loaded: MeshScene, where: str | Path) -> WorldModel:
    """The world of a loaded mesh scene: its renderer, grid and navigable floor area."""
    space = free_space(loaded.mesh, loaded.scene.bounds)
    notes = (
        f"{where}: colours from {loaded.colour_source}",
        f"{where}: floor at z = {space.floor_z:.2f} m, navigable floor {space.area_m2:.1f} m², "
        f"{len(loaded.scene.objects)} objects, {len(loaded.structural)} structural instances (never listed)",
    )
    return WorldModel(
        source="mesh",
        scene=loaded.scene,
        renderer=TriangleRenderer(loaded.mesh),
        nav=NavGrid.from_mesh(space),
        area_m2=space.area_m2,
        listed=frozenset(o.instance_id for o in loaded.scene.objects),
        mesh=loaded.mesh,
        notes=notes,
    )


def mesh_world(path: str | Path) -> WorldModel:
    """``scene.path`` of a mesh scene (a semantic mesh file or an HM3D scene directory)."""
    mesh, annotations = mesh_paths(path)
    return world_of(load_mesh_scene(mesh, annotations), path)
