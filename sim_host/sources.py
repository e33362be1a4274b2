"""The world seam: what the sim host runs on, and the sources that build it, by name.

A :class:`WorldModel` is everything of a world the sim host and the benchmark use: the
scene's objects and rooms (:class:`~sim_host.world.model.Scene`, the ground truth that
questions and scoring read), a :class:`Renderer` (``render(pose, camera) -> Frame``), a
:class:`Navigation` (moves, free-pose sampling, reachability, path distances), the floor
area T_max is computed from, and which instance ids the semantic sensor may list.

Sources (``scene.source``, each a registered kind of
:class:`~commcp_runtime.config.variants.SceneConfig` holding its own keys) are looked up by
name in :data:`sim_host.loading.SOURCES`:

* ``procedural``: a generated household (``scene.seed``, ``scene.size``), box-rendered;
* ``file``: a ``commcp-scene/1`` scene file, box-rendered;
* ``mesh``: a mesh scene (HM3D layout), rendered from its own triangles and navigated on
  a grid derived from them (:mod:`sim_host.mesh`).

A source is a function from the run's scene configuration (an instance of its kind) to a
:class:`WorldModel`; :func:`sim_host.loading.register_source` adds one, with its kind, from
any package (docs/architecture.md, "Extension points").
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from commcp_runtime.geometry import Pose2D
from commcp_runtime.grid import GridSpec
from sim_host.navigation import XY, MoveResult, NavGrid
from sim_host.render import Camera, Frame, TriangleRenderer
from sim_host.triangles import Triangles, box_triangles
from sim_host.world.model import Scene


class Renderer(Protocol):
    def render(self, pose: Pose2D, camera: Camera) -> Frame: ...


class Navigation(Protocol):
    spec: GridSpec
    free: NDArray[np.bool_]

    def is_free(self, x: float, y: float) -> bool: ...

    def move(self, start: Pose2D, goal_xy: XY, goal_yaw: float, max_step_m: float) -> MoveResult: ...

    def sample_free_poses(
        self, rng: np.random.Generator, count: int, min_separation_m: float = 1.0
    ) -> list[Pose2D]: ...

    def reachable_from(self, x: float, y: float) -> NDArray[np.bool_]: ...

    def distance_matrix(self, start: XY, points: list[XY]) -> NDArray[np.float64]: ...


@dataclass(frozen=True)
class WorldModel:
    """One world, whatever its source."""

    source: str
    scene: Scene
    renderer: Renderer
    nav: Navigation
    area_m2: float  # the floor area T_max = time.horizon(area) is computed from
    listed: frozenset[int]  # instance ids the semantic sensor lists (structure never)
    mesh: Triangles  # what is rendered (and logged to Rerun)
    notes: tuple[str, ...] = ()  # what the source wants the sim's log to say


def box_world(source: str, scene: Scene) -> WorldModel:
    """A box scene's world: the box renderer, the room/wall/object grid, the rooms' area."""
    mesh = box_triangles(scene)
    return WorldModel(
        source=source,
        scene=scene,
        renderer=TriangleRenderer(mesh),
        nav=NavGrid.from_scene(scene),
        area_m2=scene.area_m2,
        listed=frozenset(o.instance_id for o in scene.objects),
        mesh=mesh,
    )
