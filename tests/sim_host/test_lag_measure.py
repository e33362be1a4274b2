"""The live-viewer lag benchmark's "sent" time: robots' steps, never their stops (a stop's
time is released unpaced and nothing is logged at it, so no viewer can show it)."""

from __future__ import annotations

import importlib.util
import io
import sys
from pathlib import Path
from types import ModuleType

ROOT = Path(__file__).resolve().parents[2]


def bench() -> ModuleType:
    spec = importlib.util.spec_from_file_location("bench_rerun_lag", ROOT / "bench" / "bench_rerun_lag.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up
    spec.loader.exec_module(module)
    return module


def test_a_stop_is_not_counted_as_sent() -> None:
    lines = (
        "[r1]  06:40:10 I r1 agent: r1 step 4 t=21.5 at (1.2, 1.8): frontier 2/2 at (2.7, 1.5), p=0.96\n"
        "[r0]  06:40:10 I r0 agent.progress: r0 stopped at 40.2 s after 3 steps, 33 messages sent, 2 answers\n"
        "[r1]  06:40:11 I r1 agent: r1 step 5 t=22.9 at (8.8, 3.1): frontier 5/5 at (10.2, 2.9), p=0.82\n"
    )
    sent = bench().Sent()
    sent.feed(io.StringIO(lines))
    assert [t for _, t in sent.times] == [21.5, 22.9]
    assert sent.at(float("inf")) == 22.9
