"""Sim host benchmark: scene generation, render time per frame, navigation moves, and a
robot step's stages before and after the step was bounded by the move.

Usage: python bench/bench_sim.py [--runs N] [--frames N] [--steps N]
Prints medians of wall-clock times on this machine (CPU only) and the load average.
The stage table runs the earlier planner and per-pose render arithmetic (kept in
``tests/sim_host/reference_*.py``) and today's on the same steps, interleaved (which goes
first alternates), so both see the same load.
"""

from __future__ import annotations

import argparse
import itertools
import os
import statistics
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # the repository root, for tests.*

import numpy as np

from commcp_runtime.geometry import Pose2D, camera_to_world
from sim_host.navigation import NavGrid
from sim_host.render import Camera, TriangleRenderer, pose_rays
from sim_host.world import generate_scene
from tests.sim_host import reference_navigation as ref_nav
from tests.sim_host import reference_render as ref_render

STAGES = ("planning", "rays", "cast", "depth+gathers", "total")


def _median_ms(fn: Callable[[], object], runs: int) -> float:
    times = []
    for _ in range(runs):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return 1000.0 * statistics.median(times)


def _bench_generate(runs: int) -> None:
    """Scene generation per size class."""
    for size in ("small", "medium", "large"):
        seeds = iter(range(1000))

        def generate(size: str = size, seeds: Iterator[int] = seeds) -> None:
            generate_scene(next(seeds), size)

        ms = _median_ms(generate, runs)
        s = generate_scene(0, size)
        print(
            f"generate {size:6s}: {ms:7.1f} ms median of {runs}  "
            f"(seed 0: {s.area_m2:.0f} m2, {len(s.rooms)} rooms, {len(s.objects)} objects)"
        )


def _step(
    renderer: TriangleRenderer, nav: NavGrid, pose: Pose2D, goal: Pose2D, camera: Camera, old: bool
) -> list[float]:
    """One robot step (a 3 m move, then the frame at its end), timed per stage in ms."""
    t0 = time.perf_counter()
    if old:
        end = ref_nav.move(nav, pose, goal.position(), goal.yaw, 3.0).pose
    else:
        end = nav.move(pose, goal.position(), goal.yaw, 3.0).pose
    t1 = time.perf_counter()
    c2w = camera_to_world(end, camera.height_m, camera.tilt_deg)
    dirs, rays = ref_render.pose_rays(c2w, camera) if old else pose_rays(c2w, camera)
    t2 = time.perf_counter()
    tri = renderer.hit_triangles(rays)
    t3 = time.perf_counter()
    if old:
        ref_render.frame(renderer, tri, c2w, dirs, camera)
    else:
        renderer.frame(tri, c2w, dirs, camera)
    t4 = time.perf_counter()
    return [1000.0 * t for t in (t1 - t0, t2 - t1, t3 - t2, t4 - t3, t4 - t0)]


def _bench_stages(steps: int) -> None:
    """Per-step stage medians, before vs after, on one medium and one large scene."""
    camera = Camera(320, 240, 120.0, 1.5, -30.0)
    for size in ("medium", "large"):
        scene = generate_scene(0, size)
        renderer, nav = TriangleRenderer.from_scene(scene), NavGrid.from_scene(scene)
        poses = nav.sample_free_poses(np.random.default_rng(1), steps + 1)
        times: dict[bool, list[list[float]]] = {True: [], False: []}
        for i, (pose, goal) in enumerate(itertools.pairwise(poses)):
            for old in (i % 2 == 0, i % 2 == 1):
                times[old].append(_step(renderer, nav, pose, goal, camera, old))
        print(f"step stages, {size} (320x240, 3 m moves), medians of {steps} ms:")
        print("  " + " ".join(f"{name:>14s}" for name in ("", *STAGES)))
        for old, label in ((True, "before"), (False, "after")):
            medians = [statistics.median(column) for column in zip(*times[old], strict=True)]
            print("  " + " ".join([f"{label:>14s}", *(f"{m:14.2f}" for m in medians)]))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--runs", type=int, default=5, help="scenes generated per size class")
    parser.add_argument("--frames", type=int, default=20, help="frames rendered per resolution")
    parser.add_argument("--steps", type=int, default=60, help="robot steps per scene in the stage table")
    args = parser.parse_args()
    print(f"cpus={os.cpu_count()} load average (1, 5, 15 min)={_load()}")
    _bench_stages(args.steps)
    print(f"load average after the stage table: {_load()}")
    _bench_generate(args.runs)
    scene = generate_scene(0, "medium")
    build = _median_ms(lambda: TriangleRenderer.from_scene(scene), 3)
    renderer = TriangleRenderer.from_scene(scene)
    nav = NavGrid.from_scene(scene)
    poses = nav.sample_free_poses(np.random.default_rng(0), args.frames)
    print(f"renderer build (medium, {renderer.triangle_count} triangles): {build:.1f} ms")
    for width, height in ((640, 480), (320, 240)):
        camera = Camera(width, height, 120.0, 1.5, -30.0)
        renderer.render(poses[0], camera)  # warm the ray cache
        frames = iter(poses * 2)

        def render(camera: Camera = camera, frames: Iterator[Pose2D] = frames) -> None:
            renderer.render(next(frames), camera)

        ms = _median_ms(render, args.frames)
        print(f"render {width}x{height} (RGB+depth+ids): {ms:7.1f} ms/frame median of {args.frames}")
    nav_ms = _median_ms(lambda: NavGrid.from_scene(scene), 3)
    pairs = iter(itertools.pairwise(poses))

    def one_move() -> None:
        start, goal = next(pairs)
        nav.move(start, goal.position(), goal.yaw, 3.0)

    move_ms = _median_ms(one_move, min(10, len(poses) - 1))
    print(f"nav grid build (medium): {nav_ms:.1f} ms; move (3 m step): {move_ms:.1f} ms")
    print(f"load average at the end: {_load()}")


def _load() -> str:
    return ", ".join(f"{x:.2f}" for x in os.getloadavg())


if __name__ == "__main__":
    main()
