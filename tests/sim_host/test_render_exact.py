"""The renderer (camera rays set up once per camera in float64, directions computed in
place, plane numerators per triangle) against its earlier per-pose arithmetic
(``reference_render``): every frame bit for bit, on procedural scenes, a hand-built scene
and the mesh test scene, from many poses, at several cameras."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from commcp_runtime.config import load_config
from commcp_runtime.geometry import Pose2D, camera_to_world
from sim_host.loading import load_world
from sim_host.navigation import NavGrid
from sim_host.render import Camera, Frame, TriangleRenderer, _camera_rays, _world_dirs
from sim_host.world import generate_scene
from tests.sim_host import reference_render as ref
from tests.sim_host.conftest import box, two_rooms

from . import hm3d_scene as hs

CAMERAS = (
    Camera(320, 240, 120.0),
    Camera(400, 300, 90.0, 1.5, -30.0),
    Camera(97, 61, 75.0, 1.2, -10.0, 4.0),  # odd sizes, a short range: misses past max depth
    Camera(160, 120, 120.0, 0.8, 0.0),  # level: rays above the horizon
)


def _same_frame(new: Frame, old: Frame) -> bool:
    fields = ("rgb", "depth", "instance_ids", "surface", "k", "c2w")
    pairs: list[tuple[np.ndarray, np.ndarray]] = [(getattr(new, f), getattr(old, f)) for f in fields]
    return all(a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes() for a, b in pairs)


def _poses(nav: NavGrid, rng: np.random.Generator, count: int) -> list[Pose2D]:
    """Free poses with random headings, and a few anywhere (inside walls, outside)."""
    poses = nav.sample_free_poses(rng, count, min_separation_m=0.5)
    spec = nav.spec
    for _ in range(count // 4):
        x = rng.uniform(spec.x0, spec.x0 + spec.nx * spec.cell)
        y = rng.uniform(spec.y0, spec.y0 + spec.ny * spec.cell)
        poses.append(Pose2D(float(x), float(y), float(rng.uniform(-math.pi, math.pi))))
    return poses


def _worlds(tmp_path: Path) -> list[tuple[str, TriangleRenderer, NavGrid]]:
    worlds = []
    for seed, size in ((0, "small"), (1, "medium"), (2, "large")):
        scene = generate_scene(seed, size)
        worlds.append((f"{size} {seed}", TriangleRenderer.from_scene(scene), NavGrid.from_scene(scene)))
    scene = two_rooms((box(1, "sofa", (2.5, 2.0, 0.4), (1.0, 1.0, 0.8), "left"),))
    worlds.append(("two rooms", TriangleRenderer.from_scene(scene), NavGrid.from_scene(scene)))
    scene_dir = hs.write_scene_dir(tmp_path / "hm3d")
    model = load_world(load_config(None, ["scene.source=mesh", f"scene.path={scene_dir}", "robots.count=2"])).model
    assert isinstance(model.renderer, TriangleRenderer) and isinstance(model.nav, NavGrid)
    return [*worlds, ("mesh", model.renderer, model.nav)]


def test_frames_equal_the_earlier_arithmetic(tmp_path: Path) -> None:
    frames = 0
    for seed, (name, renderer, nav) in enumerate(_worlds(tmp_path)):
        rng = np.random.default_rng(seed)
        for pose in _poses(nav, rng, 6):
            for camera in CAMERAS:
                new, old = renderer.render(pose, camera), ref.render(renderer, pose, camera)
                assert _same_frame(new, old), (name, pose, camera)
                frames += 1
    assert frames >= 5 * 7 * len(CAMERAS)


@pytest.mark.parametrize("triangles_per_pixel", ["fewer", "more"])
def test_both_numerator_orders_agree(triangles_per_pixel: str) -> None:
    """Per-triangle numerators (fewer triangles than pixels) and per-pixel ones (a tiny
    image of a scene with more triangles than pixels) both give the earlier frames."""
    scene = generate_scene(3, "large")
    renderer, nav = TriangleRenderer.from_scene(scene), NavGrid.from_scene(scene)
    camera = Camera(320, 240, 120.0) if triangles_per_pixel == "fewer" else Camera(16, 12, 120.0)
    assert (renderer.triangle_count + 1 <= camera.width * camera.height) == (triangles_per_pixel == "fewer")
    for pose in nav.sample_free_poses(np.random.default_rng(9), 6):
        assert _same_frame(renderer.render(pose, camera), ref.render(renderer, pose, camera)), pose


def test_float64_rays_and_depths_equal_the_earlier_arithmetic() -> None:
    """Below the frames' float32: the float64 ray directions and plane depths themselves,
    bit for bit (a last-bit change there is mostly hidden by the rounding to float32)."""
    scene = generate_scene(1, "medium")
    renderer, nav = TriangleRenderer.from_scene(scene), NavGrid.from_scene(scene)
    rng = np.random.default_rng(4)
    tri = rng.integers(0, renderer.triangle_count + 1, 320 * 240)  # the miss row included
    for pose in _poses(nav, rng, 8):
        for camera in CAMERAS:
            c2w = camera_to_world(pose, camera.height_m, camera.tilt_deg)
            dirs = _world_dirs(c2w[:3, :3], _camera_rays(camera.width, camera.height, camera.hfov_deg))
            assert dirs.tobytes() == ref.world_dirs(pose, camera).tobytes(), (pose, camera)
        dirs = ref.world_dirs(pose, CAMERAS[0])
        new, old = renderer._plane_depth(tri, c2w[:3, 3], dirs), ref.plane_depth(renderer, tri, c2w[:3, 3], dirs)
        assert new.tobytes() == old.tobytes(), pose
