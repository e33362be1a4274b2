"""The episodes of a bench invocation: (method, scene, seed) under one set of overrides."""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

from commcp_runtime.config import RunConfig, load_config
from commcp_runtime.errors import CommCPError
from commcp_runtime.schema import METHODS  # the names; agents.methods (scipy) is not needed to check them

QUICK_SCENES = 3
DEFAULT_SEEDS = 3
# Overrides that each episode sets itself (never taken from the command line).
_PER_EPISODE = ("run", "seed", "agent.method", "scene.source", "scene.path", "output.results", "robots.count")


@dataclass(frozen=True)
class Episode:
    run_id: str
    method: str
    scene: Path
    seed: int
    overrides: tuple[str, ...]

    def config(self, results_json: Path) -> RunConfig:
        return load_config(
            None,
            [
                *self.overrides,
                f"run={self.run_id}",
                f"seed={self.seed}",
                f"agent.method={self.method}",
                f"scene.source={scene_source(self.scene)}",
                f"scene.path={self.scene}",
                f"output.results={results_json}",
            ],
        )


@dataclass(frozen=True)
class PlanSpec:
    methods: tuple[str, ...]
    split_dir: Path
    robots: int
    seeds: int
    scenes: int | None
    overrides: tuple[str, ...]


def parse_methods(text: str) -> tuple[str, ...]:
    methods = tuple(m.strip() for m in text.split(",") if m.strip())
    unknown = [m for m in methods if m not in METHODS]
    if unknown or not methods:
        raise CommCPError(f"unknown methods {unknown or text!r}; choose from {', '.join(METHODS)}")
    return methods


def scene_source(scene: Path | str) -> str:
    """``mesh`` for a mesh benchmark's ``scene_k.mesh.json`` pointer, else ``file``."""
    return "mesh" if str(scene).endswith(".mesh.json") else "file"


def scene_files(split_dir: Path, limit: int | None) -> list[Path]:
    files = sorted(p for p in split_dir.glob("scene_*.json") if not p.name.endswith(".questions.json"))
    if not files:
        raise CommCPError(f"no scene files in {split_dir}")
    return files[:limit] if limit else files


def run_suffix(robots: int, overrides: tuple[str, ...]) -> str:
    """What distinguishes this invocation's run ids from the default one (robots, rate, rest)."""
    suffix = f"-n{robots}" if robots != 2 else ""
    rest = []
    for item in overrides:
        key, _, value = item.partition("=")
        if key == "time.message_rate" and float(value) != 1.0:
            suffix += f"-mr{float(value):g}"
        elif key != "time.message_rate":
            rest.append(item)
    if rest:
        suffix += "-x" + hashlib.sha256("\n".join(sorted(rest)).encode()).hexdigest()[:8]
    return suffix


def check_overrides(overrides: tuple[str, ...] | list[str]) -> None:
    """Refuse the overrides that each episode sets itself."""
    clash = [o for o in overrides if o.partition("=")[0] in _PER_EPISODE]
    if clash:
        raise CommCPError(f"bench sets {', '.join(clash)} per episode; drop them (use --robots, --methods)")


def build_plan(spec: PlanSpec) -> list[Episode]:
    check_overrides(spec.overrides)
    overrides = (*spec.overrides, f"robots.count={spec.robots}")
    suffix = run_suffix(spec.robots, spec.overrides)
    out = []
    # Seed outermost: an unfinished bench has every method on the same scenes and seeds.
    for seed in range(spec.seeds):
        for scene in scene_files(spec.split_dir, spec.scenes):
            for method in spec.methods:
                run_id = f"b-{method}-{scene.name.split('.')[0].replace('_', '')}-s{seed}{suffix}"
                out.append(Episode(run_id, method, scene, seed, overrides))
    return out
