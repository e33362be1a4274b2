"""Calibration pairs for the conformal relevance reasoning: (observed, target, true option).

The relevance question asks how seeing one thing bears on finding a target category:
A) the same category, B) nearby and co-occurring, C) unrelated, D) structural / common.
Targets are the target categories of a calibration scene's questions that have at least
one instance in the scene. For each target ``t`` an observed thing gets:

- **A**: a scene object of category ``t`` (``household.relation(o, t) == "A"``);
- **B**: an object in the same room as an instance of ``t`` (this covers shared host
  furniture, which always stands in its guest's room) and ``relation(o, t) == "B"``;
- **C**: an object in a room holding no instance of ``t`` and ``relation(o, t) == "C"``;
- **D**: the scene's structure — "wall", "floor" and, where the scene has doors, "door" —
  observed in one of the scene's rooms (``observed_id`` 0), ``relation(s, t) == "D"``.

Objects where geometry and taxonomy disagree (same room but unrelated, or co-occurring
in general but not here) are left out, so every label is unambiguous. Sampling: up to
``per_option`` pairs of each option per (scene, target), then :func:`balance` trims
every option to the rarest option's count. All choices come from the passed Generator.
"""

from __future__ import annotations

import json
from collections import Counter
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from commcp_runtime import household as hh
from commcp_runtime.errors import CommCPError
from commcp_runtime.files import write_atomic
from commcp_runtime.schema import GroundedQuestion
from sim_host.world.model import Scene

OPTIONS = ("A", "B", "C", "D")
PAIRS_FORMAT = "commcp-calibration-pairs/1"


@dataclass(frozen=True)
class CalibrationPair:
    """One labelled sighting: what was observed, which category is sought, the answer."""

    scene_id: str
    target_category: str
    observed_id: int  # 0 for structure (walls, floor, doors)
    observed_category: str
    observed_colour: str
    observed_room: str
    option: str


def _structure(scene: Scene) -> list[str]:
    return ["wall", "floor", *(["door"] if scene.doors else [])]


def _candidates(scene: Scene, target: str) -> dict[str, list[CalibrationPair]]:
    """Every unambiguous pair for ``target`` in ``scene``, by option."""
    near = {o.room for o in scene.objects if o.category == target}
    out: dict[str, list[CalibrationPair]] = {k: [] for k in OPTIONS}
    for obj in scene.objects:
        rel = hh.relation(obj.category, target)
        label = (
            "A"
            if rel == "A"
            else "B"
            if rel == "B" and obj.room in near
            else ("C" if rel == "C" and obj.room not in near else "")
        )
        if label:
            out[label].append(
                CalibrationPair(scene.scene_id, target, obj.instance_id, obj.category, obj.colour, obj.room, label)
            )
    for part in _structure(scene):
        if hh.relation(part, target) == "D":
            out["D"] += [CalibrationPair(scene.scene_id, target, 0, part, "", r.name, "D") for r in scene.rooms]
    return out


def scene_pairs(
    scene: Scene, questions: list[tuple[GroundedQuestion, str]], rng: np.random.Generator, per_option: int = 3
) -> list[CalibrationPair]:
    """Up to ``per_option`` pairs per option for each question target present in the scene."""
    present = {o.category for o in scene.objects}
    targets = sorted({c for spec, _ in questions for c in spec.target_categories} & present)
    pairs: list[CalibrationPair] = []
    for target in targets:
        for found in _candidates(scene, target).values():
            take = rng.permutation(len(found))[:per_option]
            pairs += [found[i] for i in sorted(take)]
    return pairs


def balance(pairs: list[CalibrationPair], rng: np.random.Generator) -> list[CalibrationPair]:
    """The same number of pairs for every option (the rarest option's), order kept."""
    by_option = {k: [i for i, p in enumerate(pairs) if p.option == k] for k in OPTIONS}
    n = min(len(v) for v in by_option.values())
    keep: set[int] = set()
    for option in OPTIONS:
        indices = by_option[option]
        keep.update(indices[i] for i in rng.permutation(len(indices))[:n])
    return [p for i, p in enumerate(pairs) if i in keep]


def save_pairs(pairs: list[CalibrationPair], path: Path) -> None:
    data = {
        "format": PAIRS_FORMAT,
        "options": {"A": "same category", "B": "nearby co-occurring", "C": "unrelated", "D": "structural / common"},
        "counts": dict(sorted(Counter(p.option for p in pairs).items())),
        "pairs": [asdict(p) for p in pairs],
    }
    write_atomic(path, json.dumps(data, indent=1) + "\n")


def _pair_from(item: Any, where: str) -> CalibrationPair:
    fields = CalibrationPair.__dataclass_fields__
    if not isinstance(item, dict) or set(item) != set(fields):
        raise CommCPError(f"{where}: expected the fields {sorted(fields)}")
    for name, value in item.items():
        kind = int if name == "observed_id" else str
        if type(value) is not kind:
            raise CommCPError(f"{where}.{name}: expected {kind.__name__}, got {value!r}")
    pair = CalibrationPair(**item)
    if pair.option not in OPTIONS or pair.observed_id < 0:
        raise CommCPError(f"{where}: bad option {pair.option!r} or id {pair.observed_id}")
    return pair


def load_pairs(path: str | Path) -> list[CalibrationPair]:
    """Read a pairs file back; CommCPError naming the file and the reason on bad input."""
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise CommCPError(f"{path}: cannot read calibration pairs: {exc}") from None
    if not isinstance(data, dict) or data.get("format") != PAIRS_FORMAT:
        raise CommCPError(f"{path}: not a {PAIRS_FORMAT} file")
    items = data.get("pairs")
    if not isinstance(items, list):
        raise CommCPError(f"{path}: 'pairs' must be a list")
    return [_pair_from(item, f"{path}: pairs[{i}]") for i, item in enumerate(items)]
