"""The orientation seen in a real browser: a recording of a map whose free cells are only in
its north-east quarter, with the path there, rendered by the Rerun web viewer in headless
Chromium (``scripts/rerun_screenshot.py``); by pixel colour the path is drawn over free
cells (RvizMap white), not over unknown ones (RvizMap grey-green)."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from numpy.typing import NDArray

from commcp_runtime.viz import RerunSink, part_path
from commcp_runtime.viz import blueprint as viz_blueprint
from tests.conftest import ROOT

from .test_orientation import north_east_snapshot

PATH_RGB = (255, 120, 200)  # agents/viz.py's path colour
FREE_RGB = (255, 255, 255)  # RvizMap: 0, free
UNKNOWN_RGB = (112, 137, 134)  # RvizMap: 255, unknown
RING = 7  # pixels beside the path where the cells under it show


def near(image: NDArray[np.int16], rgb: tuple[int, int, int], tol: int) -> NDArray[np.bool_]:
    return np.asarray(np.abs(image - np.array(rgb)).max(axis=2) <= tol)


def under_the_path(image: NDArray[np.int16]) -> tuple[int, int]:
    """Free and unknown pixels ``RING`` pixels beside the path's pixels (left, right, up, down)."""
    path = near(image, PATH_RGB, 40)
    assert path.sum() > 30, "no path drawn"
    free = unknown = 0
    ys, xs = np.nonzero(path)
    h, w = path.shape
    for dy, dx in ((RING, 0), (-RING, 0), (0, RING), (0, -RING)):
        y, x = np.clip(ys + dy, 0, h - 1), np.clip(xs + dx, 0, w - 1)
        beside = image[y, x][~path[y, x]]
        free += int((np.abs(beside - np.array(FREE_RGB)).max(axis=1) <= 12).sum())
        unknown += int((np.abs(beside - np.array(UNKNOWN_RGB)).max(axis=1) <= 12).sum())
    return free, unknown


def record(target: Path) -> Path:
    import rerun.blueprint as rrb

    snap, _ = north_east_snapshot()
    spec = viz_blueprint.ViewSpec("r0 map", "map", "/", ("robots/r0/map/**",))
    bounds = (-3.0, 1.0, 3.0, 5.0)

    def blueprint() -> rrb.Blueprint:
        return rrb.Blueprint(
            viz_blueprint.view(spec, bounds),
            rrb.BlueprintPanel(state="hidden"),
            rrb.SelectionPanel(state="hidden"),
            rrb.TimePanel(state="collapsed", timeline="sim", play_state="following"),
        )

    sink = RerunSink("save", str(target), "run-browser", "r0", blueprint)
    for step in range(3):
        sink.submit(lambda rec: snap.log(rec, "r0"), t=1.0 + step, step=step)
    sink.close()
    return part_path(target, "r0")


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("chromium") is None, reason="needs chromium on PATH (apt-get install chromium)")
def test_the_browser_draws_the_path_over_free_cells(tmp_path: Path) -> None:
    from PIL import Image

    part = record(tmp_path / "run.rrd")
    png = tmp_path / "shot.png"
    argv = [sys.executable, "scripts/rerun_screenshot.py", str(part), str(png), "--size", "900,700", "--settle", "4"]
    done = subprocess.run([*argv, "--wait", "150"], cwd=ROOT, capture_output=True, text=True, timeout=240)
    assert done.returncode == 0 and png.exists(), done.stdout + done.stderr[-2000:]
    assert "shown: 3.0 s of 3.0 s" in done.stdout, done.stdout
    image = np.asarray(Image.open(png).convert("RGB"), dtype=np.int16)
    assert near(image, UNKNOWN_RGB, 12).sum() > 1000, "no unknown cells drawn: is the grid there?"
    free, unknown = under_the_path(image)
    assert free > 50 and free > 10 * unknown, f"beside the path: {free} free, {unknown} unknown pixels"
