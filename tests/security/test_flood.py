"""A hostile peer floods a whole local episode (``commcp up``) as r1 to r0 (bench/bench_hostile.py,
bench/flooder.py; docs/security.md, "Bounds"): r0's memory stays that of the undisturbed
episode and the episode's result is the same.

The flooder is a process of its own with its own Zenoh session, a peer on the run's Unix
socket (the sim host's endpoint), no multicast: the local peer mode, where nothing but the
receivers' own checks stands between it and r0 (the secure profile's router would let it
publish under r1's keys too, holding r1's certificate).
"""

from __future__ import annotations

from pathlib import Path

import pytest

from bench.bench_hostile import Episode, comparable, differences, run_episode
from tests.conftest import Children

MB = 1024  # VmHWM is in kB
RSS_SLACK_MB = 50


def episode(children: Children, directory: Path, attack: str) -> Episode:
    """A short episode (T_max 60 s: about 25 steps a robot), with ``attack``'s flooder beside it."""
    return run_episode(children, directory, attack, seed=11, scene_seed=4, t_max=60.0, timeout=300.0)


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_skip_and_far_future_floods_cost_r0_no_memory_and_change_nothing(tmp_path: Path, children: Children) -> None:
    """The issue's skip flood (Status at seq 1e9 + k x 70,000 claiming 65,536 skipped seqs
    each, at 1,400 a second) and a flood of valid 41 kB messages at far-future seqs: r0's
    peak RSS within 50 MB of the undisturbed episode's, the result identical."""
    calm = episode(children, tmp_path, "")
    assert not calm.drops, calm.drops  # an honest run drops nothing
    for attack in ("skip", "future"):
        ep = episode(children, tmp_path, attack)
        flood = ep.flood
        assert flood["heard_target"] and flood["published"] >= 2000, flood  # thousands reached r0's run
        assert ep.drops.get("beyond-window", 0) >= 1000, (attack, ep.drops)  # and r0 dropped them
        grown = (ep.r0.peak_kb - calm.r0.peak_kb) / MB
        assert grown < RSS_SLACK_MB, f"{attack}: r0 peaked {grown:.1f} MB above the undisturbed episode ({flood})"
        assert comparable(ep.result) == comparable(calm.result), (attack, differences(ep.result, calm.result))
