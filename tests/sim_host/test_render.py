"""Rendering: depth matches geometry, ids match projection and occlusion."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.typing import NDArray

from commcp_runtime.geometry import Pose2D, backproject, intrinsics, world_to_camera
from sim_host.render import (
    SURFACE_FLOOR,
    SURFACE_NONE,
    SURFACE_WALL,
    Camera,
    TriangleRenderer,
    pixel_counts,
    visible_objects,
)
from sim_host.world import generate_scene
from sim_host.world.model import DOOR_HEIGHT, Scene
from tests.sim_host.conftest import box, two_rooms

LEVEL = Camera(81, 61, 90.0, height_m=1.0, tilt_deg=0.0)


def test_fronto_parallel_wall_depth(empty_two_rooms: Scene) -> None:
    # Looking along +x from x = 1 at the dividing wall, whose near face is x = 4.95: every
    # pixel on that plane has z-depth 3.95 (z-depth, not ray length).
    frame = TriangleRenderer.from_scene(empty_two_rooms).render(Pose2D(1.0, 3.0, 0.0), LEVEL)
    assert frame.depth[30, 40] == pytest.approx(3.95, abs=0.01)
    # The central window sees only that wall (side walls and floor fall outside it).
    window = (slice(24, 37), slice(33, 48))
    assert (frame.surface[window] == SURFACE_WALL).all()
    np.testing.assert_allclose(frame.depth[window], 3.95, atol=0.01)


def test_tilted_view_backprojects_onto_floor_and_walls(empty_two_rooms: Scene) -> None:
    camera = Camera(64, 48, 120.0)  # EUC mounting: height 1.5 m, tilt -30
    pose = Pose2D(2.0, 2.0, 0.4)
    frame = TriangleRenderer.from_scene(empty_two_rooms).render(pose, camera)
    for kind, check in (
        (SURFACE_FLOOR, lambda p: np.abs(p[:, 2])),
        (SURFACE_WALL, lambda p: _distance_to_wall_faces(p)),
    ):
        depth = np.where(frame.surface == kind, frame.depth, 0.0).astype(np.float32)
        points = backproject(depth, frame.k, frame.c2w)
        assert len(points) > 50
        assert check(points).max() < 0.01


def _distance_to_wall_faces(points: NDArray[np.float64]) -> NDArray[np.float64]:
    faces_x = np.array([0.05, 4.95, 5.05, 9.95])
    faces_y = np.array([0.05, 0.55, 1.45, 3.95])  # incl. the door jambs
    dx = np.abs(points[:, :1] - faces_x).min(axis=1)
    dy = np.abs(points[:, 1:2] - faces_y).min(axis=1)
    dz = np.abs(points[:, 2] - DOOR_HEIGHT)  # the underside of the door's lintel
    return np.asarray(np.minimum(np.minimum(dx, dy), dz), dtype=np.float64)


def test_misses_and_far_hits_have_zero_depth(empty_two_rooms: Scene) -> None:
    renderer = TriangleRenderer.from_scene(empty_two_rooms)
    up = renderer.render(Pose2D(2.0, 2.0, 0.0), Camera(32, 24, 90.0, tilt_deg=80.0))
    assert (up.depth == 0).any() and (up.surface == SURFACE_NONE).any()
    assert (up.instance_ids[up.depth == 0] == 0).all()
    short = renderer.render(Pose2D(1.0, 3.0, 0.0), Camera(81, 61, 90.0, 1.0, 0.0, 3.0))
    assert short.depth.max() <= 3.0
    assert short.depth[30, 40] == 0.0  # the wall at 3.95 m is beyond range


def _hand_scene() -> Scene:
    return two_rooms(
        (
            box(1, "sofa", (3.0, 3.0, 0.5), (0.6, 0.6, 1.0), "left"),  # in front, visible
            box(2, "tv", (4.0, 3.0, 0.4), (0.3, 0.3, 0.8), "left"),  # hidden behind the sofa
            box(3, "bed", (0.5, 3.0, 0.5), (0.4, 0.4, 1.0), "left"),  # behind the camera
            box(4, "fridge", (3.0, 0.6, 0.5), (0.4, 0.4, 1.0), "left"),  # outside the fov
            box(5, "lamp", (3.5, 2.2, 0.5), (0.3, 0.3, 1.0), "left"),  # visible, to the side
            box(6, "chair", (7.0, 3.0, 0.5), (0.4, 0.4, 1.0), "right"),  # behind the wall
        )
    )


def test_visible_objects_match_projection_and_occlusion() -> None:
    scene, pose = _hand_scene(), Pose2D(1.0, 3.0, 0.0)
    frame = TriangleRenderer.from_scene(scene).render(pose, LEVEL)
    assert visible_objects(frame.instance_ids) == [1, 5]
    k = intrinsics(LEVEL.width, LEVEL.height, LEVEL.hfov_deg)
    w2c = world_to_camera(pose, LEVEL.height_m, LEVEL.tilt_deg)
    expected = []
    for obj in scene.objects:
        x, y, z = (w2c @ np.array([*obj.position, 1.0]))[:3]
        if z <= 0:
            continue
        u, v = round(k[0, 0] * x / z + k[0, 2]), round(k[1, 1] * y / z + k[1, 2])
        if 0 <= u < LEVEL.width and 0 <= v < LEVEL.height and frame.instance_ids[v, u] == obj.instance_id:
            expected.append(obj.instance_id)
    assert expected == [1, 5]


def test_min_pixels_and_counts() -> None:
    frame = TriangleRenderer.from_scene(_hand_scene()).render(Pose2D(1.0, 3.0, 0.0), LEVEL)
    counts = pixel_counts(frame.instance_ids)
    assert set(counts) == {1, 5}
    assert counts[1] > counts[5] > 0  # the sofa is nearer and larger
    assert visible_objects(frame.instance_ids, min_pixels=counts[5] + 1) == [1]


def test_generated_scene_frame_types() -> None:
    scene = generate_scene(0, "small")
    renderer = TriangleRenderer.from_scene(scene)
    camera = Camera(32, 24, 120.0)
    room = scene.rooms[0]
    x0, y0, x1, y1 = room.rect
    frame = renderer.render(Pose2D((x0 + x1) / 2, (y0 + y1) / 2, 0.0), camera)
    assert frame.rgb.shape == (24, 32, 3) and frame.rgb.dtype == np.uint8
    assert frame.depth.shape == (24, 32) and frame.depth.dtype == np.float32
    assert frame.instance_ids.dtype == np.int32
    assert set(np.unique(frame.instance_ids)) <= {0} | {o.instance_id for o in scene.objects}
    assert (frame.rgb.reshape(-1, 3)[frame.depth.ravel() > 0].sum(axis=1) > 0).all()


class _NudgedCaster:
    """Wraps the ray caster so every ray it sees is one float32 ULP off: a stand-in for a
    CPU whose ray-casting kernel rounds differently in the last bit."""

    def __init__(self, inner: object) -> None:
        self.inner = inner

    def cast_rays(self, rays: object, nthreads: int = 0) -> object:
        import open3d as o3d

        raw = rays.numpy()  # type: ignore[attr-defined]
        nudged = np.nextafter(raw, np.float32(np.inf)).astype(np.float32)
        return self.inner.cast_rays(o3d.core.Tensor.from_numpy(nudged), nthreads=nthreads)  # type: ignore[attr-defined]


class _LongerHits:
    """Wraps the ray caster so every hit distance it reports is one float32 ULP longer:
    what another machine's ray caster did to two committed benchmark records."""

    def __init__(self, inner: object) -> None:
        self.inner = inner

    def cast_rays(self, rays: object, nthreads: int = 0) -> object:
        import open3d as o3d

        hits = dict(self.inner.cast_rays(rays, nthreads=nthreads))  # type: ignore[attr-defined]
        hits["t_hit"] = o3d.core.Tensor.from_numpy(np.nextafter(hits["t_hit"].numpy(), np.float32(np.inf)))
        return hits


def test_depth_does_not_depend_on_the_ray_casters_hit_distance() -> None:
    scene = generate_scene(3, "medium")
    renderer = TriangleRenderer.from_scene(scene)
    camera = Camera(160, 120, 120.0)
    poses = [Pose2D(r.rect[0] + 1.0, r.rect[1] + 1.0, 0.7 * i) for i, r in enumerate(scene.rooms)]
    exact = [renderer.render(p, camera) for p in poses]
    renderer._raycaster = _LongerHits(renderer._raycaster)  # type: ignore[assignment]
    for frame, pose in zip(exact, poses, strict=True):
        again = renderer.render(pose, camera)
        assert np.array_equal(frame.depth, again.depth) and np.array_equal(frame.instance_ids, again.instance_ids)


def test_depth_does_not_inherit_the_ray_casters_last_bits() -> None:
    """The agents bin depth into 0.1 m cells, so one bit of depth can move a cell and change
    an episode on another machine. Depth comes from the hit triangle's plane, not from the
    caster's arithmetic: a caster one ULP off leaves it bit-identical (bar a ray that now
    hits a neighbouring triangle at an edge)."""
    scene = generate_scene(3, "medium")
    renderer = TriangleRenderer.from_scene(scene)
    camera = Camera(160, 120, 120.0)
    poses = [Pose2D(r.rect[0] + 1.0, r.rect[1] + 1.0, 0.7 * i) for i, r in enumerate(scene.rooms)]
    exact = [renderer.render(p, camera).depth for p in poses]
    renderer._raycaster = _NudgedCaster(renderer._raycaster)  # type: ignore[assignment]
    nudged = [renderer.render(p, camera).depth for p in poses]
    changed = sum(int((a != b).sum()) for a, b in zip(exact, nudged, strict=True))
    total = sum(a.size for a in exact)
    assert changed <= total * 1e-4, f"{changed} of {total} depth pixels changed"
