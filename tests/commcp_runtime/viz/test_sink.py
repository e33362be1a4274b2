"""The Rerun sink: off costs nothing, save writes a part on synthetic data, jobs never block."""

from __future__ import annotations

import functools
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from commcp_apps.viz.merge import merge_parts
from commcp_runtime.config import RerunConfig
from commcp_runtime.grid import GridSpec
from commcp_runtime.viz import NullSink, RerunSink, open_sink, part_path
from commcp_runtime.viz import blueprint as viz_blueprint
from commcp_runtime.viz import sink as sink_module
from tests.conftest import ROOT

from .helpers import rows_on, static_paths

OFF_SCRIPT = """
import sys
from commcp_runtime.config import RerunConfig, load_config
from commcp_runtime.viz import open_sink
from agents.viz import AgentViz
from sim_host.viz import SimViz
sink = open_sink(RerunConfig(), "run0", "r0")
sink.submit(lambda rec: rec.log("x", None))
viz = AgentViz(load_config(), "r0")
viz.sent(None, None)
sink.close()
assert "rerun" not in sys.modules, sorted(m for m in sys.modules if m.startswith("rerun"))
print("no rerun")
"""


def test_off_never_imports_rerun() -> None:
    done = subprocess.run([sys.executable, "-c", OFF_SCRIPT], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "no rerun" in done.stdout


def test_rerun_env_off_wins(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("RERUN", "off")
    assert isinstance(open_sink(RerunConfig(mode="save", target="x.rrd"), "run0", "r0"), NullSink)


def synthetic_steps(sink: RerunSink, steps: int) -> None:
    from agents.viz import MapSnapshot

    spec = GridSpec(-1.0, -2.0, 0.1, 40, 30)
    rng = np.random.default_rng(0)
    for i in range(steps):
        explored = rng.random(spec.shape_xy) < 0.1 * (i + 1)
        snap = MapSnapshot(
            spec,
            explored,
            explored & (rng.random(spec.shape_xy) < 0.2),
            rng.random(spec.shape_xy),
            [(0.5, 0.5), (1.5, -1.0)],
            [0.7, 0.3],
            (0.5, 0.5),
            (0.0, 0.0, 0.3 * i),
            [(0.0, 0.0), (0.1 * i, 0.0)],
        )
        sink.submit(functools.partial(MapSnapshot.log, snap, rid="r0"), t=1.5 * i, step=i)


def test_save_writes_a_part_on_the_sim_timeline(tmp_path: Path) -> None:
    target = tmp_path / "run.rrd"
    sink = RerunSink("save", str(target), "run-test", "r0", lambda: viz_blueprint.build(["r0"], (0, 0, 4, 3)))
    synthetic_steps(sink, 4)
    sink.close()
    part = part_path(target, "r0")
    rows = rows_on(part)
    for leaf in ("map/grid", "values", "map/frontiers", "map/goal", "map/pose", "map/path"):
        assert rows.get(f"robots/r0/{leaf}") == 4, rows
    assert rows_on(part, "step")["robots/r0/map/grid"] == 4
    assert sink.dropped == 0 and sink.logged == 4


def test_merge_joins_the_processes_parts(tmp_path: Path) -> None:
    target = tmp_path / "run.rrd"
    for process in ("sim", "r0"):
        sink = RerunSink("save", str(target), "run-merge", process)
        sink.submit(functools.partial(_points, path=f"robots/{process}/map/pose"), t=2.0, step=1)
        sink.submit(functools.partial(_points, path="world/rooms", static=True))
        sink.close()
    start = time.perf_counter()
    assert merge_parts(target, "run-merge") == target
    merged_s = time.perf_counter() - start
    assert {"robots/sim/map/pose", "robots/r0/map/pose"} <= set(rows_on(target))
    assert "world/rooms" in static_paths(target)
    assert not Path(f"{target}.parts").exists() and merged_s < 30


def _points(rec: object, path: str, static: bool = False) -> None:
    import rerun as rr

    assert isinstance(rec, rr.RecordingStream)
    rec.log(path, rr.Points3D([(0.0, 0.0, 0.0)]), static=static)


def test_full_queue_drops_the_oldest_and_never_blocks(tmp_path: Path) -> None:
    sink = RerunSink("save", str(tmp_path / "run.rrd"), "run-drop", "r0", queue_size=3)
    gate = threading.Event()

    def hold(rec: object) -> None:
        gate.wait(10)

    sink.submit(hold)
    time.sleep(0.5)  # the worker holds the first job
    start = time.perf_counter()
    for i in range(10):
        sink.submit(functools.partial(_points, path=f"p/{i}"), t=float(i))
    assert time.perf_counter() - start < 0.05
    gate.set()
    sink.close()
    assert sink.dropped == 7
    assert set(rows_on(part_path(tmp_path / "run.rrd", "r0"))) == {"p/7", "p/8", "p/9"}


def test_unreachable_viewer_is_a_warning_not_a_block(
    monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    monkeypatch.setattr(sink_module, "CONNECT_WAIT_S", 1.0)
    closed = socket.socket()  # bound and never listening: connections to it are refused,
    closed.bind(("127.0.0.1", 0))  # and nobody else can take the port during the test
    port = closed.getsockname()[1]
    try:
        _check_unreachable(port, caplog)
    finally:
        closed.close()


def _check_unreachable(port: int, caplog: pytest.LogCaptureFixture) -> None:
    sink = RerunSink("connect", f"rerun+http://127.0.0.1:{port}/proxy", "run-closed", "r0")
    start = time.perf_counter()
    for i in range(20):
        sink.submit(functools.partial(_points, path="p"), t=float(i))
    assert time.perf_counter() - start < 0.05
    sink.close()
    assert not sink._thread.is_alive() and "no viewer" in caplog.text


def test_blueprint_for_many_robots() -> None:
    import rerun.blueprint as rrb

    for n in (1, 2, 5):
        assert isinstance(viz_blueprint.build([f"r{i}" for i in range(n)], (0.0, 0.0, 12.0, 9.0)), rrb.Blueprint)
