"""The sim host's side of a robot's restart: publication record, rejoin reply, grace.

In-process: a real :class:`SimHost` on an in-memory bus (tests.fakes), driven through its handlers.
"""

from __future__ import annotations

import asyncio
from collections.abc import Awaitable, Callable

import numpy as np
import pytest

from commcp_runtime import keys
from commcp_runtime.bus import Bus
from commcp_runtime.config import load_config
from commcp_runtime.errors import CommCPError, SchemaError
from commcp_runtime.schema import (
    AnswerRecord,
    HistoryQuery,
    Observation,
    Rejoin,
    RejoinQuery,
    ViewQuery,
)
from sim_host import rejoin
from sim_host.faults import PublicationRecord
from sim_host.loading import load_world
from sim_host.process import SimHost
from tests.fakes import MemoryNetwork, messages

RUN = "rj"


def request(seq: int, sender: str = "r1", run: str = RUN) -> bytes:
    return messages.request(seq, sender, run=run, qid=f"q{seq}").to_bytes()


def asked(instance: str) -> bytes:
    """A rejoin query from the agent process ``instance``."""
    return RejoinQuery(instance=instance).to_bytes()


def status(seq: int, sender: str = "r1") -> bytes:
    return messages.status(seq, sender, run=RUN).to_bytes()


def test_the_record_keeps_each_robots_publications_by_seq() -> None:
    async def scenario() -> None:
        rec = PublicationRecord(RUN, ["r0", "r1"])
        rec.add(keys.robot_topic(RUN, "r1", "request"), request(0))
        rec.add(keys.robot_topic(RUN, "r1", "status"), status(2))
        rec.add(keys.robot_topic(RUN, "r1", "request"), request(0, run="other"))  # another run
        rec.add(keys.robot_topic(RUN, "r1", "request"), request(1, sender="r0"))  # not its sender
        rec.add(keys.robot_topic(RUN, "r9", "request"), request(1, sender="r9"))  # not a robot of the run
        rec.add(keys.robot_topic(RUN, "r1", "request"), b"garbage")
        assert rec.contiguous("r1") == 0 and rec.beyond("r1") == [2] and rec.rejected == 1
        assert rec.contiguous("r0") == -1 and rec.payloads("r0") == []
        assert not await rec.wait_contiguous("r1", 2, timeout=0.05)
        asyncio.get_running_loop().call_later(0.05, rec.add, keys.robot_topic(RUN, "r1", "status"), status(1))
        assert await rec.wait_contiguous("r1", 2, timeout=5.0)
        assert rec.payloads("r1") == [request(0), status(1), status(2)]
        rec.add(keys.robot_topic(RUN, "r1", "status"), status(0))  # a seq is never replaced
        assert rec.payloads("r1")[0] == request(0)

    asyncio.run(scenario())


def action(
    rid: str,
    seq: int,
    kind: str,
    goal: tuple[float, float] = (0.0, 0.0),
    answers: tuple[AnswerRecord, ...] = (),
    comm_seq: int = -1,
) -> bytes:
    return messages.action(seq, kind, rid, run=RUN, goal=goal, answers=answers, comm_seq=comm_seq)


Step = Callable[[str, bytes], Awaitable[bytes]]


async def started_host(grace: float) -> tuple[SimHost, Bus, dict[str, Step]]:
    cfg = load_config(
        overrides=[
            f"run={RUN}",
            "scene.seed=4",
            "robots.count=2",
            f"robots.rejoin_grace_s={grace}",
            "camera.width=64",
            "camera.height=48",
        ]
    )
    world = await asyncio.to_thread(load_world, cfg)
    bus = MemoryNetwork().open().as_bus()
    host = SimHost(cfg, world, bus)
    host.serve()
    steps = {rid: host._make_step_handler(rid) for rid in world.starts}
    return host, bus, steps


async def both_observe(steps: dict[str, Step]) -> None:
    await asyncio.wait_for(asyncio.gather(*(steps[r]("k", action(r, 0, "observe")) for r in steps)), 10)


def test_a_vanished_robot_keeps_its_place_for_the_grace_then_is_lost() -> None:
    async def scenario() -> None:
        host, bus, steps = await started_host(grace=0.6)
        try:
            await both_observe(steps)  # both think at t = 0
            host._vanished("r1")
            x, y = host.episode.robots["r0"].pose.x, host.episode.robots["r0"].pose.y
            r0 = asyncio.ensure_future(steps["r0"]("k", action("r0", 1, "move", (x + 1.0, y))))
            await asyncio.sleep(0.3)
            assert not r0.done()  # r1 may still come back and act at t = 0: r0 waits
            assert not host.episode.robots["r1"].lost
            obs = Observation.from_bytes(await asyncio.wait_for(r0, 5))  # released once r1 is lost
            assert obs.sim_time > 0
            r1 = host.episode.robots["r1"]
            assert r1.lost and [e.kind for e in r1.events] == ["vanished", "lost"]
            assert "did not rejoin within 0.6 s" in r1.events[-1].reason
            rejoin = Rejoin.from_bytes(await host._make_rejoin_handler("r1")("k", asked("")))
            assert rejoin.state == "lost" and "did not rejoin" in rejoin.reason
        finally:
            await bus.close()

    asyncio.run(scenario())


def test_a_rejoining_robot_gets_its_progress_answers_and_publications() -> None:
    async def scenario() -> None:
        host, bus, steps = await started_host(grace=1.0)
        try:
            for seq in range(3):
                host.record.add(keys.robot_topic(RUN, "r1", "request"), request(seq))
            await both_observe(steps)
            q = next(q for q in host.spec.questions if q.owner == "r1")
            x, y, _ = host.episode.robots["r1"].pose.x, host.episode.robots["r1"].pose.y, 0
            answer = AnswerRecord(qid=q.qid, letter="B", answered_by="r0", confidence=0.95)
            moved = asyncio.ensure_future(steps["r1"]("k", action("r1", 1, "move", (x + 1.0, y), (answer,), 2)))
            await asyncio.sleep(0.05)
            host._vanished("r1")
            rejoining = asyncio.ensure_future(host._rejoin("r1"))
            await asyncio.sleep(0.1)
            assert not rejoining.done()  # its step is in flight (r0 thinks at 0): the rejoin waits for it
            await steps["r0"]("k", action("r0", 1, "stop"))  # r0 stops: r1's step is released
            rejoin = await asyncio.wait_for(rejoining, 5)
            latest = Observation.from_bytes(await moved)
            assert rejoin.state == "rejoin" and rejoin.next_seq == 2 and rejoin.comm_seq == 2
            assert rejoin.answers == (answer,)
            assert [v.step for v in rejoin.views] == [1, 2] and rejoin.views[-1].pose == latest.pose
            assert rejoin.own_publications() == [request(s) for s in range(3)]
            again = Observation.from_bytes(await steps["r1"]("k", action("r1", 1, "observe")))
            assert again.sim_time == latest.sim_time  # the last action, re-sent, gets the same observation
            view = Observation.from_bytes(await host._make_view_handler("r1")("k", ViewQuery(index=1).to_bytes()))
            assert view.step == 2 and np.array_equal(view.depth, latest.depth)
            await asyncio.sleep(1.2)  # past the grace: it rejoined, so it is not lost
            r1 = host.episode.robots["r1"]
            assert not r1.lost and r1.rejoins == 1 and [e.kind for e in r1.events] == ["vanished", "rejoined"]
            result = host.episode.result(RUN, 1, "s", 1.0, "commcp", 0, 0.0, "b")
            assert result.robots[1].rejoins == 1 and len(result.robots[1].events) == 2
        finally:
            await bus.close()

    asyncio.run(scenario())


@pytest.mark.parametrize(
    "bad,why",
    [
        (ViewQuery(index=9).to_bytes(), "got 9"),
        (b"1", "payload: too short"),
        (HistoryQuery(first=0, last=0).to_bytes(), "schema: expected commcp.ViewQuery/1, got 'commcp.HistoryQuery/1'"),
        (ViewQuery(index=10).to_bytes().replace(b'"index":10', b'"index":-1'), "index: must be >= 0"),
    ],
)
def test_a_view_out_of_range_is_refused_with_a_clear_error(bad: bytes, why: str) -> None:
    async def scenario() -> None:
        host, bus, steps = await started_host(grace=1.0)
        try:
            await both_observe(steps)
            with pytest.raises(SchemaError, match=r"view query of r1 wants an index 0\.\.0") as raised:
                await host._make_view_handler("r1")("k", bad)
            assert why in str(raised.value)
        finally:
            await bus.close()

    asyncio.run(scenario())


def test_a_rejoin_is_believed_only_from_a_new_instance_after_the_old_one_vanished(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """r1 asks its rejoin key again without ever crashing (issue 30): refused, counted, and
    ``rejoins`` stays 0; a retry of the live instance gets its reply and counts nothing; a new
    instance after the old one vanished is counted once."""
    monkeypatch.setattr(rejoin, "PROOF_WAIT_S", 0.1)

    async def scenario() -> None:
        host, bus, steps = await started_host(grace=30.0)
        ask = host._make_rejoin_handler("r1")
        try:
            assert Rejoin.from_bytes(await ask("k", asked("a1"))).state == "fresh"
            await both_observe(steps)
            assert Rejoin.from_bytes(await ask("k", asked("a1"))).state == "rejoin"  # the same process asks again
            for nonce in ("b1", "b2", ""):
                with pytest.raises(CommCPError, match="rejoin refused"):
                    await ask("k", asked(nonce))
            not_hex = asked("abcdefab").replace(b"abcdefab", b"not hex!")
            for bad in (b"a1", not_hex):  # not a rejoin query; not a hex nonce
                with pytest.raises(SchemaError, match="rejoin refused: "):
                    await ask("k", bad)
            r1 = host.episode.robots["r1"]
            assert r1.rejoins == 0 and r1.events == [] and host._refused.count("rejoin") == 3
            result = host.episode.result(RUN, 1, "s", 1.0, "commcp", 0, 0.0, "b")
            assert [r.rejoins for r in result.robots] == [0, 0]
            host._vanished("r1")
            assert Rejoin.from_bytes(await ask("k", asked("c1"))).state == "rejoin"
            assert Rejoin.from_bytes(await ask("k", asked("c1"))).state == "rejoin"  # its retry
            with pytest.raises(CommCPError, match="rejoin refused"):
                await ask("k", asked("d1"))
            assert r1.rejoins == 1 and [e.kind for e in r1.events] == ["vanished", "rejoined"]
            assert "r1" not in host._grace
        finally:
            await bus.close()

    asyncio.run(scenario())
