"""The procedural household generator: one seed, one scene, always the same one."""

from __future__ import annotations

import numpy as np

from sim_host.world.furnish import furnish
from sim_host.world.layout import generate_floor_plan
from sim_host.world.model import Scene

# Target floor areas per size class; kept inside the paper's buckets (<150, 150-250,
# >=250 m2) with a margin, since snapping the outline to 10 cm moves the area a little.
SIZE_CLASSES: dict[str, tuple[float, float]] = {
    "small": (80.0, 145.0),
    "medium": (155.0, 245.0),
    "large": (255.0, 350.0),
}


def generate_scene(seed: int, size_class: str | None = None, target_area_m2: float | None = None) -> Scene:
    """A furnished multi-room home, a pure function of the arguments.

    ``target_area_m2`` wins over ``size_class``; with neither, the class is drawn from
    the seed. Every random choice comes from one ``np.random.default_rng(seed)``.
    """
    rng = np.random.default_rng(seed)
    area = _target_area(rng, size_class, target_area_m2)
    plan = generate_floor_plan(rng, area)
    scene = Scene(
        scene_id="",
        seed=seed,
        bounds=plan.bounds,
        rooms=plan.rooms,
        walls=plan.walls,
        doors=plan.doors,
        objects=furnish(rng, plan),
    )
    return Scene(**{**scene.__dict__, "scene_id": f"proc-{scene.size_class}-{seed}"})


def _target_area(rng: np.random.Generator, size_class: str | None, target_area_m2: float | None) -> float:
    if target_area_m2 is not None:
        if not 30.0 <= target_area_m2 <= 1000.0:
            raise ValueError(f"target area must be in [30, 1000] m2, got {target_area_m2}")
        return float(target_area_m2)
    if size_class is None:
        size_class = sorted(SIZE_CLASSES)[int(rng.integers(len(SIZE_CLASSES)))]
    if size_class not in SIZE_CLASSES:
        raise ValueError(f"size class must be one of {sorted(SIZE_CLASSES)}, got {size_class!r}")
    lo, hi = SIZE_CLASSES[size_class]
    return float(rng.uniform(lo, hi))
