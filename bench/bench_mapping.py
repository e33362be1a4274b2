"""Per-step cost of the agent's mapping library on box-room scenes.

Usage: .venv/bin/python bench/bench_mapping.py [--frames 40] [--seed 0] [--no-reference] [--cpu]

For each scene (~150 m² and ~300 m², 5 m rooms with doors and a table per room) and each
resolution, a robot walks a serpentine path through every room; each step integrates one
depth frame (EUC camera: hfov 120°, 1.5 m high, tilted −30°) and runs the per-step
mapping work. Rendering the depth image is timed separately and not part of the step.

Each frame is run through the package's code ("new") and, unless ``--no-reference``,
through the pre-issue-18 reference kept in ``tests/agents/mapping/reference`` ("ref"),
one right after the other, so both see the same frames and the same machine load. The
TSDF (off by default in the agent, ``agent.fuse_tsdf``) is the same code in both and is
timed once per frame. ``step`` is the agent's default step (grids to select, no TSDF);
``+tsdf`` adds the TSDF. The table gives medians over the frames, in milliseconds of
wall-clock time, or with ``--cpu`` of this thread's CPU time (steadier on a shared machine:
time spent waiting for a core is left out).
"""

from __future__ import annotations

import argparse
import itertools
import math
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from statistics import median
from types import ModuleType
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # the repository root, for tests.*

import numpy as np

from agents.mapping import floor_maps, frontiers, selection, values
from agents.mapping.tsdf import TsdfVolume
from commcp_runtime.geometry import Pose2D, camera_to_world, intrinsics
from commcp_runtime.grid import GridSpec
from tests.agents.mapping.boxworld import BoxScene, room_grid_scene
from tests.agents.mapping.reference import frontiers as ref_frontiers
from tests.agents.mapping.reference import grids as ref_grids
from tests.agents.mapping.reference import selection as ref_selection
from tests.agents.mapping.reference import values as ref_values

ROOM_M = 5.0
QUESTIONS = ("q0", "q1")
STAGES = ("grids", "island", "frontiers", "values", "select")
clock = time.perf_counter  # main() switches it to time.thread_time for --cpu


@dataclass(frozen=True)
class Impl:
    """One implementation of the mapping step: its four modules."""

    name: str
    floor_maps: ModuleType
    frontiers: ModuleType
    values: ModuleType
    selection: ModuleType


NEW = Impl("new", floor_maps, frontiers, values, selection)
REFERENCE = Impl("ref", ref_grids, ref_frontiers, ref_values, ref_selection)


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
        self.times: dict[str, list[float]] = {name: [] for name in (*STAGES, "step")}
        self._t = self._t0 = clock()

    def start(self) -> None:
        self._t = self._t0 = clock()

    def lap(self, name: str) -> None:
        now = clock()
        self.times[name].append((now - self._t) * 1e3)
        self._t = now

    def stop(self) -> None:
        self.times["step"].append((clock() - self._t0) * 1e3)


class Agent:
    """One implementation's map state over a walk, timed stage by stage."""

    def __init__(self, impl: Impl, spec: GridSpec, start: tuple[float, float], seed: int) -> None:
        self.impl, self.spec = impl, spec
        self.grids: Any = impl.floor_maps.FloorGrids(spec, start_xy=start)
        self.values: Any = impl.values.ValueMaps(spec)
        self.rng = np.random.default_rng(seed)
        self.watch = Stopwatch()
        self.n_frontiers: list[int] = []

    def step(self, depth: np.ndarray, k: np.ndarray, c2w: np.ndarray, pose: Pose2D, step: int) -> None:
        impl, watch = self.impl, self.watch
        watch.start()
        self.grids.integrate(depth, k, c2w)
        watch.lap("grids")
        island = self.grids.island(pose.position())
        watch.lap("island")
        unexplored = self.grids.unexplored()
        found = impl.frontiers.detect_frontiers(self.spec, island, self.grids.explored, unexplored, pose.position())
        watch.lap("frontiers")
        # Stand-in VLM values (random), written 2 m ahead for each open question.
        ahead = (pose.x + 2.0 * math.cos(pose.yaw), pose.y + 2.0 * math.sin(pose.yaw))
        for q in QUESTIONS:
            self.values.write_own(q, ahead, float(self.rng.random()))
        final = self.values.final(QUESTIONS)
        watch.lap("values")
        view = impl.selection.MapView(self.spec, unexplored, self.grids.occupied, final)
        impl.selection.select_frontier(view, found, pose.position(), pose.yaw, step, self.rng)
        watch.lap("select")
        watch.stop()
        self.n_frontiers.append(len(found))


def run(
    scene: BoxScene, rooms: tuple[int, int], size: tuple[int, int], frames: int, seed: int, impls: list[Impl]
) -> tuple[dict[str, dict[str, float]], dict[str, float]]:
    """Per implementation, the median ms of each stage and of the step; and the shared
    figures (tsdf, render, cells, TSDF blocks)."""
    width, height = size
    k = intrinsics(width, height, 120.0)
    spec = GridSpec.from_bounds(*scene.bounds, margin=0.5)
    poses = serpentine(*rooms, frames)
    agents = [Agent(impl, spec, poses[0].position(), seed) for impl in impls]
    tsdf, shared = TsdfVolume(), {"tsdf": list[float](), "render": list[float]()}
    for step, pose in enumerate(poses):
        c2w = camera_to_world(pose, 1.5, -30.0)
        t0 = clock()
        depth = scene.render_depth(k, c2w, width, height)
        t1 = clock()
        tsdf.integrate(depth, k, c2w)
        shared["render"].append((t1 - t0) * 1e3)
        shared["tsdf"].append((clock() - t1) * 1e3)
        for agent in agents:
            agent.step(depth, k, c2w, pose, step)
    tsdf_ms = median(shared["tsdf"])
    out = {}
    for agent in agents:
        row = {name: median(v) for name, v in agent.watch.times.items()}
        # The step with the TSDF fused as well, frame by frame.
        row["+tsdf"] = median(a + b for a, b in zip(agent.watch.times["step"], shared["tsdf"], strict=True))
        row["#front"] = float(median(agent.n_frontiers))
        out[agent.impl.name] = row
    return out, {"tsdf": tsdf_ms, "render": median(shared["render"]), "cells": float(spec.nx * spec.ny)}


def _load() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=40)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--no-reference", action="store_true", help="time the package's code only")
    parser.add_argument("--cpu", action="store_true", help="CPU time of this thread instead of wall-clock")
    args = parser.parse_args()
    global clock
    clock = time.thread_time if args.cpu else time.perf_counter
    impls = [NEW] if args.no_reference else [REFERENCE, NEW]
    print(f"{'CPU' if args.cpu else 'wall-clock'} ms; load average before: {_load()}")
    header = ["scene", "res", "code", "tsdf", *STAGES, "step", "+tsdf", "render", "#front", "cells"]
    print(" | ".join(f"{h:>9}" for h in header))
    for rooms in ((3, 2), (4, 3)):
        scene = room_grid_scene(*rooms, room_m=ROOM_M)
        area = rooms[0] * rooms[1] * ROOM_M**2
        for size in ((640, 480), (320, 240)):
            rows, shared = run(scene, rooms, size, args.frames, args.seed, impls)
            for name, r in rows.items():
                cells = [f"{area:.0f} m²", f"{size[0]}x{size[1]}", name, f"{shared['tsdf']:.1f}"]
                cells += [f"{r[s]:.2f}" for s in (*STAGES, "step", "+tsdf")]
                cells += [f"{shared['render']:.0f}", f"{r['#front']:.0f}", f"{shared['cells']:.0f}"]
                print(" | ".join(f"{c:>9}" for c in cells))
    print(f"load average after: {_load()}")


if __name__ == "__main__":
    main()
