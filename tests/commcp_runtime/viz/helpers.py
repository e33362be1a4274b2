"""Reading a recording back: entity paths with data on a timeline."""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

from rerun.chunk import RrdReader


def rows_on(path: Path, timeline: str = "sim") -> dict[str, int]:
    """Rows per entity path (without the leading slash) on ``timeline``."""
    rows: dict[str, int] = defaultdict(int)
    for chunk in RrdReader(path).stream().to_chunks():
        if not chunk.is_static and timeline in chunk.timeline_names:
            rows[chunk.entity_path.lstrip("/")] += chunk.num_rows
    return dict(rows)


def static_paths(path: Path) -> set[str]:
    return {c.entity_path.lstrip("/") for c in RrdReader(path).stream().to_chunks() if c.is_static}


def drawn(entities: tuple[str, ...], hidden: tuple[str, ...] = ()) -> list[str]:
    """The entity patterns a view shows (``p/**`` stands for ``p`` and its subtree)."""
    return [e for e in entities if e not in hidden]


def has_data(pattern: str, paths: set[str]) -> bool:
    if pattern.endswith("/**"):
        root = pattern[:-3]
        return any(p == root or p.startswith(root + "/") for p in paths)
    return pattern in paths
