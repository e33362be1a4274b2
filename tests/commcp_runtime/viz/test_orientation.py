"""Every 2-D map layer the right way up, checked from the recording without eyes.

A known asymmetric map (free cells and high values only in the north-east quarter of a
grid whose origin is off zero; the path, goal, frontier and a detection in that quarter)
is logged the way an agent logs it, read back from the saved part, and each GridMap is
placed the way Rerun 0.41 documents and draws it (:func:`gridmap_cell`): ``translation``
is the lower-left corner of the grid, and the first row of ``data`` is the top row (the
largest y; the viewer's GridMap visualizer puts the texture's top-left corner at
``translation + height * cell_size`` along y and its rows run down, towards -y). The free
cells must then lie under the path point, and nowhere else.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from agents.viz import MapSnapshot, occupancy
from commcp_runtime.grid import GridSpec
from commcp_runtime.viz import RerunSink, part_path, paths

FREE, UNKNOWN = 0, 255


def gridmap_cell(grid: dict[str, Any], x: float, y: float) -> tuple[int, int] | None:
    """(row, column) of the GridMap's data that Rerun draws at world (x, y), or None when
    (x, y) is off the map; Rerun's convention, not the project's."""
    fmt = grid["format"][0]
    width, height = fmt["width"], fmt["height"]
    cell = grid["cell_size"][0]
    tx, ty, _ = grid["translation"][0]
    col = math.floor((x - tx) / cell)
    up = math.floor((y - ty) / cell)  # cells above the lower-left corner
    if not (0 <= col < width and 0 <= up < height):
        return None
    return height - 1 - up, col


def gridmap_value(grid: dict[str, Any], x: float, y: float) -> int | None:
    rc = gridmap_cell(grid, x, y)
    if rc is None:
        return None
    row, col = rc
    return int(grid["data"][0][row * grid["format"][0]["width"] + col])


def read_back(part: Path) -> dict[str, dict[str, Any]]:
    """Per entity path (no leading slash): its latest row, each component by its field
    name (a list of instances)."""
    from rerun.chunk import RrdReader

    out: dict[str, dict[str, Any]] = {}
    for chunk in RrdReader(part).stream().to_chunks():
        batch = chunk.to_record_batch()
        fields: dict[str, Any] = {}
        for i, field in enumerate(batch.schema):
            if ":" in field.name:
                fields[field.name.split(":", 1)[1]] = batch.column(i).to_pylist()[-1]
        out.setdefault(chunk.entity_path.lstrip("/"), {}).update(fields)
    return out


def north_east_snapshot() -> tuple[MapSnapshot, tuple[float, float]]:
    spec = GridSpec(-3.0, 1.0, 0.5, 12, 8)  # x in [-3, 3), y in [1, 5): north-east is x > 0, y > 3
    explored = np.zeros(spec.shape_xy, dtype=bool)
    explored[spec.nx // 2 :, spec.ny // 2 :] = True
    occupied = np.zeros_like(explored)
    occupied[-1, -1] = True  # the north-east corner cell is a wall
    values = np.zeros(spec.shape_xy)
    values[spec.nx // 2 :, spec.ny // 2 :] = 1.0
    here = (1.6, 4.1)
    snap = MapSnapshot(
        spec,
        explored,
        occupied,
        values,
        frontiers=[(2.2, 3.3)],
        weights=[1.0],
        goal=(2.2, 3.3),
        pose=(*here, 0.0),
        path=[(0.4, 3.4), here],
        detections=(("bed", (1.0, 4.5, 0.4)),),
    )
    return snap, here


def test_free_cells_lie_under_the_path_in_rerun_convention(tmp_path: Path) -> None:
    snap, here = north_east_snapshot()
    target = tmp_path / "run.rrd"
    sink = RerunSink("save", str(target), "run-orient", "r0")
    sink.submit(lambda rec: snap.log(rec, "r0"), t=1.0, step=0)
    sink.close()
    logged = read_back(part_path(target, "r0"))
    grid, values = logged[paths.robot("r0", "map/grid")], logged[paths.robot("r0", "values")]
    spec = snap.spec
    path = [tuple(p[:2]) for p in logged[paths.robot("r0", "map/path")]["strips"][0]]
    assert path[-1] == pytest.approx(here)
    # Every point layer is in world metres: each lies on a free cell of the drawn grid.
    points = [
        *path,
        *(tuple(p[:2]) for p in logged[paths.robot("r0", "map/frontiers")]["positions"]),
        *(tuple(p[:2]) for p in logged[paths.robot("r0", "map/goal")]["positions"]),
        *(tuple(p[:2]) for p in logged[paths.robot("r0", "map/detections")]["positions"]),
    ]
    for x, y in points:
        assert gridmap_value(grid, x, y) == FREE, f"({x:.2f}, {y:.2f}) is drawn on {gridmap_value(grid, x, y)}"
        assert gridmap_value(values, x, y) == 255, (x, y)
    # ... and the drawn grid is the robot's map cell for cell: unknown outside the quarter,
    # the wall in the north-east corner.
    cells = occupancy(snap.explored, snap.occupied)
    for ix in range(spec.nx):
        for iy in range(spec.ny):
            cx, cy = spec.x0 + (ix + 0.5) * spec.cell, spec.y0 + (iy + 0.5) * spec.cell
            assert gridmap_value(grid, cx, cy) == cells[ix, iy], (ix, iy)
    assert gridmap_value(grid, 2.9, 4.9) == 100
    assert gridmap_value(grid, -2.9, 1.1) == UNKNOWN and gridmap_value(values, -2.9, 1.1) == 0
