"""Sim host benchmark: scene generation, render time per frame, navigation moves.

Usage: python bench/bench_sim.py [--runs N] [--frames N]
Prints medians of wall-clock times on this machine (CPU only).
"""

from __future__ import annotations

import argparse
import itertools
import os
import statistics
import time
from collections.abc import Callable, Iterator

import numpy as np

from commcp_runtime.geometry import Pose2D
from sim_host.navigation import NavGrid
from sim_host.render import Camera, TriangleRenderer
from sim_host.world import generate_scene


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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--runs", type=int, default=5, help="scenes generated per size class")
    parser.add_argument("--frames", type=int, default=20, help="frames rendered per resolution")
    args = parser.parse_args()
    print(f"cpus={os.cpu_count()} load={os.getloadavg()[0]:.2f}")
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


if __name__ == "__main__":
    main()
