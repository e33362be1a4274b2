from __future__ import annotations

import asyncio

import numpy as np
import pytest

from sim_host.clock import Scheduler


async def robot(sched: Scheduler, rid: str, rng: np.random.Generator, steps: int, log: list[tuple[float, str]]) -> None:
    t = 0.0
    for _ in range(steps):
        await asyncio.sleep(float(rng.uniform(0, 0.004)))  # thinking takes wall time, not sim time
        t += float(rng.uniform(0.1, 3.0))
        await sched.advance(rid, t)
        log.append((t, rid))
    sched.retire(rid)


@pytest.mark.parametrize("n_robots", [2, 3])
@pytest.mark.parametrize("seed", range(5))
def test_observations_are_released_in_time_order(n_robots: int, seed: int) -> None:
    async def scenario() -> list[tuple[float, str]]:
        rids = [f"r{i}" for i in range(n_robots)]
        released: list[tuple[float, str]] = []
        sched = Scheduler(rids, message_rate=1.0, on_release=lambda t, rid: released.append((t, rid)))
        rngs = [np.random.default_rng([seed, i]) for i in range(n_robots)]
        log: list[tuple[float, str]] = []
        await asyncio.wait_for(
            asyncio.gather(*(robot(sched, r, g, 25, log) for r, g in zip(rids, rngs, strict=True))), 10
        )
        assert released == sorted(released, key=lambda x: x[0])
        return released

    log = asyncio.run(scenario())
    times = [t for t, _ in log]
    assert times == sorted(times) and len(log) == 25 * n_robots


def test_a_thinking_robot_holds_back_later_observations() -> None:
    async def scenario() -> None:
        sched = Scheduler(["r0", "r1"], message_rate=1.0)
        fast = asyncio.create_task(sched.advance("r0", 5.0))
        await asyncio.sleep(0.01)
        assert not fast.done()  # r1 still thinks at t=0 and could send a message
        slow = asyncio.create_task(sched.advance("r1", 2.0))
        await asyncio.sleep(0.01)
        assert slow.done() and not fast.done()  # r1 (t=2) goes first; it now thinks at 2
        sched.retire("r1")
        await asyncio.wait_for(fast, 1)

    asyncio.run(scenario())


def test_marks_follow_message_visibility() -> None:
    sched = Scheduler(["r0", "r1"], message_rate=2.0)
    end = sched.record_messages("r0", 1.0, (3, 4), comm_seq=2)
    assert end == pytest.approx(2.0)
    assert sched.marks("r1", 1.0) == {"r0": -1}  # free publications become visible just after
    assert sched.marks("r1", 1.01) == {"r0": 2}
    assert sched.marks("r1", 1.5) == {"r0": 3}
    assert sched.marks("r1", 2.0) == {"r0": 4}
    assert sched.marks("r0", 9.0) == {"r1": -1}


def test_a_lost_robot_does_not_block_the_others() -> None:
    async def scenario() -> None:
        sched = Scheduler(["r0", "r1"], message_rate=1.0)
        waiting = asyncio.create_task(sched.advance("r0", 3.0))
        await asyncio.sleep(0.01)
        assert not waiting.done()
        sched.retire("r1")
        await asyncio.wait_for(waiting, 1)
        assert sched.live == ["r0"]

    asyncio.run(scenario())


def test_realtime_mode_never_waits() -> None:
    async def scenario() -> None:
        sched = Scheduler(["r0", "r1"], message_rate=1.0, realtime=True)
        await asyncio.wait_for(sched.advance("r0", 100.0), 1)
        assert sched.marks("r0", 100.0) == {}

    asyncio.run(scenario())


def test_nobody_starts_before_every_robot_joined() -> None:
    async def scenario() -> None:
        sched = Scheduler(["r0", "r1"], message_rate=1.0)
        first = asyncio.create_task(sched.advance("r0", 0.0))
        await asyncio.sleep(0.01)
        assert not first.done()  # r1 has not sent its first action yet
        second = asyncio.create_task(sched.advance("r1", 0.0))
        await asyncio.wait_for(asyncio.gather(first, second), 1)

    asyncio.run(scenario())
