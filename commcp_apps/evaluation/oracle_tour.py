"""The oracle-tour upper bound: how soon a team that knows where every target object is
could have seen all of them.

For each robot, from its start pose (the same ``load_world`` the sim uses, so the same
starts per seed), the tour visits the nearest reachable free cell of every evidence object
of the robot's own questions: a greedy nearest-neighbour order improved by 2-opt on the
open path, with 8-connected shortest-path distances on the sim's ``NavGrid`` (0.1 m
cells), at ``time.speed`` (1 m/s). A question counts as answered (correctly) when its
last evidence object is reached; the team's time is the max over robots. Rotation,
messages and reasoning cost nothing, so no method can beat it.
"""

from __future__ import annotations

import itertools

import numpy as np
from numpy.typing import NDArray

from commcp_runtime.config import RunConfig
from sim_host.loading import World, load_world
from sim_host.sources import Navigation


def distance_matrix(
    nav: Navigation, start: tuple[float, float], points: list[tuple[float, float]]
) -> NDArray[np.float64]:
    """Shortest-path metres between the start (index 0) and the points (1..n)."""
    return nav.distance_matrix(start, points)


def tour_length(order: list[int], dist: NDArray[np.float64]) -> float:
    """Length of the open path 0 -> order[0] -> order[1] ... (indices into ``dist``)."""
    path = [0, *order]
    return float(sum(dist[a, b] for a, b in itertools.pairwise(path)))


def greedy_order(dist: NDArray[np.float64]) -> list[int]:
    left, here, order = set(range(1, len(dist))), 0, []
    while left:
        here = min(left, key=lambda j: (dist[here, j], j))
        order.append(here)
        left.discard(here)
    return order


def two_opt(order: list[int], dist: NDArray[np.float64]) -> list[int]:
    """Reverse segments while that shortens the open path."""
    best, improved = list(order), True
    while improved:
        improved = False
        for i in range(len(best) - 1):
            for j in range(i + 1, len(best)):
                cand = best[:i] + best[i : j + 1][::-1] + best[j + 1 :]
                if tour_length(cand, dist) < tour_length(best, dist) - 1e-9:
                    best, improved = cand, True
    return best


def arrival_times(order: list[int], dist: NDArray[np.float64], speed: float) -> dict[int, float]:
    """Seconds at which the tour reaches each point index."""
    out, t, here = {}, 0.0, 0
    for j in order:
        t += float(dist[here, j]) / speed
        out[j], here = t, j
    return out


def robot_tour(world: World, rid: str, speed: float) -> dict[str, float]:
    """Per own question: when the robot's oracle tour has reached all its evidence objects."""
    objects = {o.instance_id: o for o in world.scene.objects}
    owned = [q for q, _ in world.questions if q.owner == rid]
    points: list[tuple[float, float]] = []
    index: dict[str, list[int]] = {}
    for q in owned:
        ids = [i for i in q.evidence_ids if i in objects]
        index[q.qid] = list(range(len(points) + 1, len(points) + 1 + len(ids)))
        points += [(objects[i].position[0], objects[i].position[1]) for i in ids]
    if not points:
        return {q.qid: 0.0 for q in owned}
    dist = distance_matrix(world.nav, world.starts[rid].position(), points)
    dist[~np.isfinite(dist)] = 0.0  # an unreachable object cannot be walked to; do not charge it
    order = two_opt(greedy_order(dist), dist)
    times = arrival_times(order, dist, speed)
    return {qid: max((times[j] for j in js), default=0.0) for qid, js in index.items()}


def oracle_result(cfg: RunConfig) -> dict[str, object]:
    """An EpisodeResult-shaped dict for the oracle tour of ``cfg``'s scene, seed and team."""
    world = load_world(cfg)
    t_max = cfg.time.horizon(world.area_m2)
    times: dict[str, float] = {}
    for rid in world.starts:
        times.update(robot_tour(world, rid, cfg.time.speed))
    completion = max(times.values(), default=0.0)
    questions = [{"qid": q.qid, "correct": True, "time_answered": times.get(q.qid, 0.0)} for q, _ in world.questions]
    return {
        "method": "oracle-tour",
        "scene_id": world.scene.scene_id,
        "area_m2": world.area_m2,
        "t_max": t_max,
        "questions": questions,
        "robots": [],
        "success_rate": 1.0,
        "completion_time": completion,
        "ntc": completion / t_max,
        "backend": "ground truth",
    }
