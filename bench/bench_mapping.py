"""Per-step cost of the agent's mapping library on box-room scenes.

Usage: .venv/bin/python bench/bench_mapping.py [--frames 20] [--seed 0]

For each scene (~150 m² and ~300 m², 5 m rooms with doors and a table per room) and each
resolution, a robot walks a serpentine path through every room; each step integrates one
depth frame (EUC camera: hfov 120°, 1.5 m high, tilted −30°) and runs the per-step
mapping work. Rendering the depth image is timed separately and not part of the step.
The table gives medians over the frames, in milliseconds.
"""

from __future__ import annotations

import argparse
import itertools
import math
import time
from statistics import median

import numpy as np

from agents.mapping.frontiers import detect_frontiers
from agents.mapping.grids import FloorGrids
from agents.mapping.selection import MapView, select_frontier
from agents.mapping.tsdf import TsdfVolume
from agents.mapping.values import ValueMaps
from commcp_runtime.geometry import Pose2D, camera_to_world, intrinsics
from commcp_runtime.grid import GridSpec
from tests.agents.mapping.boxworld import BoxScene, room_grid_scene

ROOM_M = 5.0
QUESTIONS = ("q0", "q1")
STAGES = ("tsdf", "grids", "island", "frontiers", "values", "select")


def serpentine(rooms_x: int, rooms_y: int, frames: int) -> list[Pose2D]:
    """Poses evenly spaced along a path through every room centre (via the doors)."""
    pts: list[tuple[float, float]] = []
    for j in range(rooms_y):
        order = range(rooms_x) if j % 2 == 0 else reversed(range(rooms_x))
        pts += [((i + 0.5) * ROOM_M, (j + 0.5) * ROOM_M) for i in order]
    seg = [math.dist(a, b) for a, b in itertools.pairwise(pts)]
    total, poses = sum(seg), list[Pose2D]()
    for s in np.linspace(0.0, total, frames, endpoint=False):
        k, rest = 0, float(s)
        while rest > seg[k]:
            rest -= seg[k]
            k += 1
        (ax, ay), (bx, by) = pts[k], pts[k + 1]
        f = rest / seg[k]
        # Sway the heading so that frames also look at walls and room corners.
        yaw = math.atan2(by - ay, bx - ax) + 0.8 * math.sin(len(poses))
        poses.append(Pose2D(ax + f * (bx - ax), ay + f * (by - ay), yaw))
    return poses


class Stopwatch:
    """Milliseconds per named stage, one entry per frame."""

    def __init__(self) -> None:
        self.times: dict[str, list[float]] = {name: [] for name in (*STAGES, "render", "step")}
        self._t = time.perf_counter()

    def start(self) -> None:
        self._t = time.perf_counter()

    def lap(self, name: str) -> None:
        now = time.perf_counter()
        self.times[name].append((now - self._t) * 1e3)
        self._t = now


def run(scene: BoxScene, rooms: tuple[int, int], width: int, height: int, frames: int, seed: int) -> dict[str, float]:
    k = intrinsics(width, height, 120.0)
    spec = GridSpec.from_bounds(*scene.bounds, margin=0.5)
    poses = serpentine(*rooms, frames)
    grids = FloorGrids(spec, start_xy=poses[0].position())
    tsdf, values = TsdfVolume(), ValueMaps(spec)
    rng = np.random.default_rng(seed)
    watch, n_frontiers = Stopwatch(), []
    for step, pose in enumerate(poses):
        c2w = camera_to_world(pose, 1.5, -30.0)
        watch.start()
        depth = scene.render_depth(k, c2w, width, height)
        watch.lap("render")
        t0 = time.perf_counter()
        tsdf.integrate(depth, k, c2w)
        watch.lap("tsdf")
        grids.integrate(depth, k, c2w)
        watch.lap("grids")
        island = grids.island(pose.position())
        watch.lap("island")
        unexplored = grids.unexplored()
        frontiers = detect_frontiers(spec, island, grids.explored, unexplored, pose.position())
        watch.lap("frontiers")
        # Stand-in VLM values (random), written 2 m ahead for each open question.
        ahead = (pose.x + 2.0 * math.cos(pose.yaw), pose.y + 2.0 * math.sin(pose.yaw))
        for q in QUESTIONS:
            values.write_own(q, ahead, float(rng.random()))
        final = values.final(QUESTIONS)
        watch.lap("values")
        view = MapView(spec, unexplored, grids.occupied, final)
        select_frontier(view, frontiers, pose.position(), pose.yaw, step, rng)
        watch.lap("select")
        watch.times["step"].append((time.perf_counter() - t0) * 1e3)
        n_frontiers.append(len(frontiers))
    out = {name: median(v) for name, v in watch.times.items()}
    out["frontiers_n"] = float(median(n_frontiers))
    out["cells"] = float(spec.nx * spec.ny)
    out["tsdf_blocks"] = float(tsdf.block_count)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    header = ["scene", "res", *STAGES, "step", "render", "#front", "cells", "blocks"]
    print(" | ".join(f"{h:>9}" for h in header))
    for rooms in ((3, 2), (4, 3)):
        scene = room_grid_scene(*rooms, room_m=ROOM_M)
        area = rooms[0] * rooms[1] * ROOM_M**2
        for width, height in ((640, 480), (320, 240)):
            r = run(scene, rooms, width, height, args.frames, args.seed)
            cells = [f"{area:.0f} m²", f"{width}x{height}"]
            cells += [f"{r[name]:.1f}" for name in (*STAGES, "step", "render")]
            cells += [f"{r['frontiers_n']:.0f}", f"{r['cells']:.0f}", f"{r['tsdf_blocks']:.0f}"]
            print(" | ".join(f"{c:>9}" for c in cells))


if __name__ == "__main__":
    main()
