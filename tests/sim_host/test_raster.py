"""The raster renderer (OpenGL picks each pixel's triangle) against the ray caster: the same
frames on procedural and mesh scenes up to silhouette pixels; a frame drawn off the GL
context's thread is refused; a missing EGL is one clear error; ``sim.renderer`` is checked."""

from __future__ import annotations

import threading
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from commcp_runtime.config import load_config
from commcp_runtime.errors import ConfigError
from commcp_runtime.geometry import Pose2D, world_to_camera
from sim_host.loading import load_world
from sim_host.navigation import NavGrid
from sim_host.raster import RasterError, RasterPicker, RasterThreadError
from sim_host.render import Camera, TriangleRenderer
from sim_host.world import generate_scene

from . import hm3d_scene as hs

CAMERAS = (Camera(320, 240, 120.0), Camera(97, 61, 75.0, 1.2, -10.0, 4.0), Camera(160, 120, 120.0, 0.8, 0.0))


@pytest.fixture
def closing() -> Iterator[list[TriangleRenderer]]:
    made: list[TriangleRenderer] = []
    yield made
    for renderer in made:
        renderer.close()


def _worlds(tmp_path: Path) -> list[tuple[str, TriangleRenderer, NavGrid]]:
    worlds = []
    for seed, size in ((0, "small"), (1, "medium"), (2, "large")):
        scene = generate_scene(seed, size)
        worlds.append((f"{size} {seed}", TriangleRenderer.from_scene(scene), NavGrid.from_scene(scene)))
    scene_dir = hs.write_scene_dir(tmp_path / "hm3d")
    model = load_world(load_config(None, ["scene.source=mesh", f"scene.path={scene_dir}", "robots.count=2"])).model
    assert isinstance(model.renderer, TriangleRenderer) and isinstance(model.nav, NavGrid)
    return [*worlds, ("mesh", model.renderer, model.nav)]


def test_raster_frames_agree_with_the_ray_caster(tmp_path: Path, closing: list[TriangleRenderer]) -> None:
    pixels = same_id = same_depth = identical = 0
    for seed, (name, cast, nav) in enumerate(_worlds(tmp_path)):
        raster = cast.with_picker("raster")
        closing.append(raster)
        assert raster.picker == "raster" and cast.with_picker("raycast") is cast
        for pose in nav.sample_free_poses(np.random.default_rng(seed), 8, min_separation_m=0.5):
            for camera in CAMERAS:
                a, b = cast.render(pose, camera), raster.render(pose, camera)
                assert a.rgb.shape == b.rgb.shape and a.depth.dtype == b.depth.dtype, name
                pixels += a.depth.size
                same_id += int((a.instance_ids == b.instance_ids).sum())
                same_depth += int((np.abs(a.depth - b.depth) <= 1e-3).sum())
                identical += int((a.depth == b.depth).sum())
    assert pixels > 4 * 8 * 40_000
    assert same_id / pixels >= 0.9999, same_id / pixels
    assert same_depth / pixels >= 0.9999, same_depth / pixels
    assert identical / pixels >= 0.9998, identical / pixels  # the same triangle: the same float64 plane depth


def test_a_frame_drawn_off_the_context_thread_is_refused() -> None:
    scene = generate_scene(0, "small")
    mesh = TriangleRenderer.from_scene(scene)._mesh
    picker = RasterPicker(mesh.vertices, mesh.triangles, mesh.count)
    camera = Camera(64, 48, 90.0)
    w2c = world_to_camera(Pose2D(2.0, 2.0, 0.0), camera.height_m, camera.tilt_deg)
    try:
        assert "llvmpipe" in picker.start() or picker.start()
        assert picker.pick(w2c, camera).shape == (64 * 48,)  # through the picker's own thread
        with pytest.raises(RasterThreadError, match="off the GL context's thread"):
            picker.draw(w2c, camera)  # this (the test's) thread does not own the context
        errors: list[BaseException] = []

        def other() -> None:
            try:
                picker.draw(w2c, camera)
            except RasterThreadError as exc:
                errors.append(exc)

        thread = threading.Thread(target=other)
        thread.start()
        thread.join(10)
        assert len(errors) == 1
    finally:
        picker.close()


def test_no_egl_is_one_clear_error(monkeypatch: pytest.MonkeyPatch) -> None:
    import moderngl

    def missing(**_: object) -> None:
        raise Exception("libEGL.so: cannot open shared object file")

    monkeypatch.setattr(moderngl, "create_standalone_context", missing)
    mesh = TriangleRenderer.from_scene(generate_scene(0, "small"))._mesh
    picker = RasterPicker(mesh.vertices, mesh.triangles, mesh.count)
    try:
        wanted = r"libEGL\.so.*apt-get install .*libgl1-mesa-dri.*--sim\.renderer=raycast"
        with pytest.raises(RasterError, match=wanted):
            picker.start()
    finally:
        picker.close()


def test_the_renderer_key_is_checked() -> None:
    assert load_config(None, []).sim.renderer == "raster"
    assert load_config(None, ["sim.renderer=raycast"]).sim.renderer == "raycast"
    with pytest.raises(ConfigError, match=r"sim\.renderer"):
        load_config(None, ["sim.renderer=gpu"])
    with pytest.raises(ValueError, match="picker"):
        TriangleRenderer.from_scene(generate_scene(0, "small"), "gpu")  # type: ignore[arg-type]
