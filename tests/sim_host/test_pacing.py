"""Wall-clock pacing for a live viewer: observations wait until sim time / pace, counted
from the first; unpaced and non-live runs never wait."""

from __future__ import annotations

import asyncio

import pytest

from commcp_runtime.config import load_config
from sim_host.pacing import Pacer


def test_delays_follow_sim_time_over_pace_from_the_first_observation() -> None:
    pacer = Pacer(5.0)
    assert pacer.delay(2.0, now=100.0) == 0.0  # the first one sets the origin: sim 0 at 99.6
    assert pacer.delay(7.0, now=100.2) == pytest.approx(0.8)  # due at 99.6 + 7 / 5 = 101.0
    assert pacer.delay(7.0, now=101.5) == 0.0  # late: never a negative wait
    assert pacer.delay(4.0, now=100.0) == pytest.approx(0.4)


def test_unpaced_never_waits() -> None:
    pacer = Pacer(0.0)
    assert pacer.delay(0.0, 5.0) == 0.0 and pacer.delay(1e6, 5.0) == 0.0


def test_wait_sleeps_the_delay() -> None:
    async def main() -> float:
        pacer = Pacer(10.0)
        loop = asyncio.get_running_loop()
        await pacer.wait(0.0)
        start = loop.time()
        await pacer.wait(3.0)  # 0.3 s after the origin
        return loop.time() - start

    assert 0.25 <= asyncio.run(main()) < 2.0


def test_only_a_live_viewer_paces_the_sim() -> None:
    assert load_config(None, []).rerun.live_pace == 0.0
    assert load_config(None, ["rerun.mode=save", "rerun.target=x.rrd"]).rerun.live_pace == 0.0
    assert load_config(None, ["rerun.mode=serve"]).rerun.live_pace == 2.5
    assert (
        load_config(None, ["rerun.mode=connect", "rerun.target=rerun+http://127.0.0.1:9876/proxy"]).rerun.live_pace
        == 2.5
    )
    assert load_config(None, ["rerun.mode=serve", "rerun.pace=0"]).rerun.live_pace == 0.0


def test_a_warmup_holds_everything_after_the_first_observations() -> None:
    pacer = Pacer(5.0, warmup_s=10.0)
    assert pacer.delay(0.0, now=100.0) == 0.0  # the first frames go at once
    assert pacer.delay(0.0, now=100.5) == 0.0  # so do the other robots' first frames
    assert pacer.delay(2.0, now=100.5) == pytest.approx(9.9)  # due at 100 + 10 + 2 / 5
    assert pacer.delay(2.0, now=111.0) == 0.0


def test_the_warmup_is_only_for_a_paced_live_viewer() -> None:
    assert load_config(None, ["rerun.mode=serve"]).rerun.live_warmup_s == 30.0
    assert load_config(None, ["rerun.mode=serve", "rerun.pace=0"]).rerun.live_warmup_s == 0.0
    assert load_config(None, ["rerun.mode=save", "rerun.target=x.rrd"]).rerun.live_warmup_s == 0.0
    assert load_config(None, ["rerun.mode=serve", "rerun.warmup_s=0"]).rerun.live_warmup_s == 0.0


def test_serve_tells_the_user_how_long_the_clock_waits_for_the_viewer(capsys: pytest.CaptureFixture[str]) -> None:
    from commcp_apps.viz import launch

    launch.prepare(load_config(None, ["rerun.mode=serve"]))
    assert "the sim's clock waits 30 s after the first frames" in capsys.readouterr().out
    launch.prepare(load_config(None, ["rerun.mode=serve", "rerun.pace=0"]))
    line = capsys.readouterr().out
    assert "open http://127.0.0.1:9090/" in line and "waits" not in line
