"""Addressed messages between robots' buses (in memory: tests.fakes.MemoryBus, whose key
expressions match as Zenoh's do): each robot receives what is sent to it and never a
message or answer addressed to another, while a wildcard subscriber (the sim
host's record) sees every publication; the receivers' inboxes still account for every seq
of each sender without asking any history (docs/architecture.md, "Key expressions")."""

from __future__ import annotations

import asyncio
from collections.abc import Callable

from agents.process import AgentProcess
from commcp_runtime import keys
from commcp_runtime.bus import Sample
from commcp_runtime.config import RunConfig
from commcp_runtime.schema import CalibratedMessage, PublicationMeta, Request, SharedAnswer, Status
from tests.fakes import MemoryNetwork, messages

RUN = "fan"
ROBOTS = [f"r{i}" for i in range(4)]
M = 3  # messages each robot sends to its one partner


def partner(rid: str) -> str:
    return ROBOTS[(ROBOTS.index(rid) + 1) % len(ROBOTS)]


def owner(rid: str) -> str:
    return ROBOTS[(ROBOTS.index(rid) + 2) % len(ROBOTS)]


def message(rid: str, i: int) -> CalibratedMessage:
    chair = messages.seen(i + 1, "chair")
    return messages.message(0, rid, partner(rid), run=RUN, target="chair", relevant=(chair,), text=f"{rid} #{i}")


def answer(rid: str) -> SharedAnswer:
    return messages.answer(0, rid, owner(rid), run=RUN, qid="q2", letter="A", probabilities=(0.95, 0.05), relevance=0.9)


def status(rid: str) -> Status:
    return messages.status(0, rid, run=RUN, step=1)


def request(rid: str) -> Request:
    return messages.request(0, rid, run=RUN, target="chair")


def tap(on_sample: Callable[[Sample], None], keys_heard: list[str]) -> Callable[[Sample], None]:
    def seen(sample: Sample) -> None:
        keys_heard.append(sample.key)
        on_sample(sample)

    return seen


async def exchange() -> tuple[dict[str, list[str]], list[str], dict[str, AgentProcess], dict[str, int]]:
    """Every robot: a request, M messages to its partner interleaved with an answer to another, a status."""
    heard: dict[str, list[str]] = {rid: [] for rid in ROBOTS}
    record: list[str] = []
    network = MemoryNetwork()
    async with network.open() as hub:
        hub.subscribe_callback(keys.robot_everything(RUN), lambda s: record.append(s.key))
        buses = [network.open() for _ in ROBOTS]
        try:
            procs = {
                rid: AgentProcess(RunConfig(run=RUN), rid, bus.as_bus()) for rid, bus in zip(ROBOTS, buses, strict=True)
            }
            for rid, proc in procs.items():
                proc.inbox.recover = None  # nothing may be asked of a history: the metas must do
                # mypy checks this instance attribute against the unbound def (self, sample): hence [assignment]
                proc.inbox.on_sample = tap(proc.inbox.on_sample, heard[rid])  # type: ignore[method-assign, assignment]
                proc.listen()  # the agent's own subscriptions
            for rid, proc in procs.items():
                proc.publish("request", request(rid))
                for i in range(M):
                    proc.publish("message", message(rid, i))
                    if i == 1:
                        proc.publish("answer", answer(rid))
                proc.publish("status", status(rid))
            marks = {rid: proc.seq - 1 for rid, proc in procs.items()}
            waits = [
                proc.inbox.wait_for({s: m for s, m in marks.items() if s != rid}, timeout=10.0)
                for rid, proc in procs.items()
            ]
            missing = await asyncio.gather(*waits)
            assert all(not m for m in missing), missing
            await asyncio.sleep(0.05)  # anything misrouted would land meanwhile
            return heard, record, procs, marks
        finally:
            for bus in buses:
                await bus.close()


def test_each_robot_receives_only_what_is_addressed_to_it() -> None:
    heard, record, procs, marks = asyncio.run(exchange())
    n = len(ROBOTS)
    for rid, got in heard.items():
        addressed = [k for k in got if keys.receiver_of_key(k) is not None]
        assert addressed, rid
        assert all(keys.receiver_of_key(k) == rid for k in addressed), (rid, addressed)
        assert len([k for k in addressed if "/message/" in k]) == M  # from its one sender, not M (N - 1)
        assert len([k for k in addressed if "/answer/" in k]) == 1
        assert "misrouted" not in procs[rid].inbox.counts
        pubs = procs[rid].inbox.take({s: m for s, m in marks.items() if s != rid})
        messages = [p for p in pubs if isinstance(p, CalibratedMessage)]
        answers = [p for p in pubs if isinstance(p, SharedAnswer)]
        assert [m.recipient for m in messages] == [rid] * M
        assert [a.owner for a in answers] == [rid]
        assert sum(isinstance(p, Request | Status) for p in pubs) == 2 * (n - 1)
    # the wildcard record hears every publication: N x (request, M messages, an answer, status)
    assert len(record) == n * (M + 3)
    assert len({k for k in record if "/message/" in k}) == n


def test_a_live_sample_addressed_to_another_is_dropped() -> None:
    """Whatever the routing, the inbox never keeps a message whose key names another receiver."""
    proc = AgentProcess(RunConfig(run=RUN), "r1", None)  # type: ignore[arg-type]
    stray = message("r3", 0).to_bytes()  # r3's message is for r0
    proc.inbox.on_sample(
        Sample(keys.robot_topic(RUN, "r3", "message", "r0"), stray, None, PublicationMeta(prev=-1).to_bytes())
    )
    assert proc.inbox.counts.get("misrouted") == 1
    assert proc.inbox.take(None) == []
