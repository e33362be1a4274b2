"""Soak: one oracle worker serves episode after episode without growing (bench/bench_soak.py)."""

from __future__ import annotations

import re
import subprocess

import pytest

from tests.conftest import ROOT, Children

EPISODES = 20  # the soak: a leak of the old kind (+40 % RSS an episode) shows after 2
VERDICT = re.compile(r"soak: episodes=(\d+) rss_growth_pct=(-?[\d.]+) fds_growth_pct=(-?[\d.]+) (PASS|FAIL)")


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_one_worker_serving_episodes_in_turn_does_not_grow(children: Children) -> None:
    proc = children.start(str(ROOT / "bench" / "bench_soak.py"), "--episodes", str(EPISODES), "--t-max", "40",
                          "--episode-timeout", "240")  # fmt: skip
    try:
        out, err = proc.communicate(timeout=840)
    except subprocess.TimeoutExpired:
        pytest.fail("the soak did not finish within 840 s")  # the fixture stops it and its children
    text = out.decode(errors="replace")
    verdict = VERDICT.search(text)
    assert verdict, f"no verdict line (exit {proc.returncode}):\n{text[-3000:]}\n{err.decode(errors='replace')[-3000:]}"
    episodes, rss, fds = int(verdict[1]), float(verdict[2]), float(verdict[3])
    assert episodes == EPISODES
    assert rss < 10.0, f"worker RSS grew {rss:.1f} % after episode 1:\n{text}"
    assert fds < 10.0, f"worker descriptors grew {fds:.1f} % after episode 1:\n{text}"
    assert proc.returncode == 0
