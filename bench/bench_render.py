"""Render time per frame, ray caster against rasterizer: box and mesh scenes, 320 x 240 by default.

Usage: python bench/bench_render.py [--frames N] [--width W --height H]

Worlds, each built through its world source as the sim host builds it:

* ``box``: a procedural household (seed 0, medium), the box renderer;
* ``mesh``: the HM3D-layout test scene (tests/sim_host/hm3d_scene.py: a 45° wall, 14
  objects, an appearance mesh), rendered from its own triangles;
* ``mesh-1M``: the same scene with every semantic face split 4^6 ways (about the triangle
  count of an HM3D semantic mesh, 0.5 to 2 M), so the ray caster's cost per triangle shows.

Prints per world: triangles, build seconds (both renderers, the GL context included),
median ms per frame of each renderer (``sim.renderer`` = raycast / raster: the sim's own
``Sensors.sense``, render plus the visible-object list, one thread), the raster speed-up,
the share of pixels whose instance id agrees, and the ratios to ``box``. Frames are taken
from the same free poses of each world (its own sampler, seed 0), both renderers pose by pose.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # the repository root, for tests.*

import numpy as np
import open3d as o3d

from commcp_runtime.config import load_config
from sim_host.loading import load_world
from sim_host.render import PICKERS, Camera
from sim_host.sensors import Sensors
from tests.sim_host import hm3d_scene as hs


def _dense_scene(folder: Path, levels: int) -> Path:
    """The test scene with its semantic mesh subdivided ``levels`` times (4^levels faces each)."""
    scene_dir = hs.write_scene_dir(folder, scene_id="DenseScene", number=1)
    semantic, _ = hs.z_up_meshes()
    dense = semantic.subdivide_midpoint(levels)
    hs.write_glb(scene_dir / "DenseScene.semantic.glb", hs.to_y_up(dense))
    return scene_dir


def _measure(name: str, overrides: list[str], camera: Camera, frames: int) -> dict[str, float]:
    """ms per frame of each picker on the same poses, interleaved pose by pose (the same
    load for both), with how many pixels' instance ids agree."""
    start = time.perf_counter()
    world = load_world(load_config(None, [*overrides, "robots.count=1"]))
    sensors = {p: Sensors.of_world(world.model, camera, p) for p in PICKERS}
    for s in sensors.values():
        s.start()
    build = time.perf_counter() - start
    poses = world.nav.sample_free_poses(np.random.default_rng(0), frames, 0.3)
    times: dict[str, list[float]] = {p: [] for p in PICKERS}
    same = pixels = 0
    for pose in [poses[0], *poses]:  # the first pose once more as a warm-up (ray tables, first GL frame)
        seen = {}
        for picker, s in sensors.items():
            t = time.perf_counter()
            seen[picker] = s.sense(pose)
            times[picker].append(time.perf_counter() - t)
        a, b = (seen[p].frame.instance_ids for p in PICKERS)
        same, pixels = same + int((a == b).sum()), pixels + a.size
    ms = {p: 1000.0 * statistics.median(t[1:]) for p, t in times.items()}
    for s in sensors.values():
        s.close()
    print(f"| {name} | {world.model.mesh.count:,} | {build:.2f} | {ms['raycast']:.2f} | {ms['raster']:.2f} "
          f"| {ms['raycast'] / ms['raster']:.1f}x | {same / pixels:.5%} |", flush=True)  # fmt: skip
    return ms


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--frames", type=int, default=60)
    parser.add_argument("--width", type=int, default=320)
    parser.add_argument("--height", type=int, default=240)
    parser.add_argument("--levels", type=int, default=6, help="subdivision levels of the dense mesh (4^levels)")
    args = parser.parse_args()
    camera = Camera(args.width, args.height, 90.0)
    o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)
    print(f"{args.width}x{args.height}, {args.frames} frames, load {os.getloadavg()[0]:.2f} (1 min)")
    print(
        "| world | triangles | build s | raycast ms / frame | raster ms / frame | raster speed-up | same instance id |"
    )
    print("|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        mesh_dir = hs.write_scene_dir(Path(tmp))
        dense_dir = _dense_scene(Path(tmp), args.levels)
        box = _measure("box (procedural seed 0, medium)", ["scene.seed=0", "scene.size=medium"], camera, args.frames)
        mesh = _measure("mesh (test scene)", ["scene.source=mesh", f"scene.path={mesh_dir}"], camera, args.frames)
        dense = _measure(
            f"mesh-{4**args.levels}x", ["scene.source=mesh", f"scene.path={dense_dir}"], camera, args.frames
        )
    for picker in PICKERS:
        ratios = f"mesh {mesh[picker] / box[picker]:.2f}, dense mesh {dense[picker] / box[picker]:.2f}"
        print(f"{picker}: ratio to box: {ratios}")
    print(f"load after: {' '.join(f'{x:.2f}' for x in os.getloadavg())} (1, 5, 15 min; a shared machine)")


if __name__ == "__main__":
    main()
