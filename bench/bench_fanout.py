"""Message fan-out: deliveries and bytes per robot, robots hearing every message vs addressed keys.

Usage: python bench/bench_fanout.py [--robots 2 4 8 16] [--messages M]

N robots, each its own Zenoh session connected to one hub (a Unix socket, as ``commcp
up`` runs them), each sends M calibrated messages to one partner (the next robot). Two
key schemes:

* ``broadcast`` (before): a message on ``robot/<sender>/message``, every robot subscribed
  to ``robot/*/*``: each message reaches all N - 1 partners, who drop what is not theirs,
  and its sender's own subscription (Zenoh delivers a session's puts to its own matching
  subscribers): N x M x N deliveries;
* ``addressed`` (now): ``robot/<sender>/message/<receiver>`` with the robots' own
  subscriptions (``commcp_runtime.keys.robot_inbox``): Zenoh routes it to its receiver
  only: N x M deliveries.

A recorder on the hub subscribes to ``robot/**`` (as the sim host's record does) and must
see all N x M messages in both. Deliveries are counted in the receivers' callbacks; bytes
are what each delivered sample carries (key, payload, attachment: the 8-byte send stamp
and, addressed, the meta naming the receiver's previous seq), Zenoh's framing not
included. Everything runs in this process and every session is closed on every path.
"""

from __future__ import annotations

import argparse
import asyncio
from dataclasses import dataclass, field
from functools import partial

from agents.links import Addressing
from commcp_apps.launcher import local_hub, socket_dir
from commcp_runtime import keys
from commcp_runtime.bus import Bus, BusConfig, Sample
from commcp_runtime.schema import CalibratedMessage, SeenObject

RUN = "fanout"


@dataclass
class Tally:
    deliveries: int = 0
    nbytes: int = 0
    foreign: int = 0  # delivered, addressed to another robot
    keys_seen: list[str] = field(default_factory=list)

    def add(self, sample: Sample, me: str | None) -> None:
        self.deliveries += 1
        self.nbytes += len(sample.key) + len(sample.payload) + 8 + len(sample.meta)
        if me is not None and CalibratedMessage.from_bytes(sample.payload).recipient != me:
            self.foreign += 1


def message(sender: str, to: str, i: int) -> bytes:
    objs = tuple(
        SeenObject(category="chair", colour="red", position=(1.0 + k, 2.0), probability=0.9, instance_id=i * 8 + k)
        for k in range(4)
    )
    return CalibratedMessage(
        run=RUN, sender=sender, seq=i, sim_time=float(i), recipient=to, qid="q1", target="chair",
        relevant=objs[:3], possible_targets=objs[3:], position=(2.5, 2.0),
        text="a red chair at (1.0, 2.0); a red chair at (2.0, 2.0); ...", filter="conformal",
    ).to_bytes()  # fmt: skip


async def one(endpoint: str, n: int, m: int, scheme: str) -> tuple[list[Tally], Tally]:
    robots = [f"r{i}" for i in range(n)]
    tallies = [Tally() for _ in robots]
    record = Tally()
    async with await Bus.open(BusConfig(listen=(endpoint,))) as hub:
        hub.subscribe_callback(keys.robot_everything(RUN), lambda s: record.add(s, None))
        buses: list[Bus] = []
        try:
            for rid, tally in zip(robots, tallies, strict=True):
                bus = await Bus.open(BusConfig(connect=(endpoint,)))
                buses.append(bus)
                subs = keys.robot_inbox(RUN, rid) if scheme == "addressed" else [f"commcp/{RUN}/robot/*/*"]
                for key in subs:
                    bus.subscribe_callback(key, partial(tally.add, me=rid))
            await asyncio.sleep(0.5 + 0.05 * n)  # the subscriptions reach every session
            for i, (rid, bus) in enumerate(zip(robots, buses, strict=True)):
                to, addressing = robots[(i + 1) % n], Addressing()
                for j in range(m):
                    if scheme == "addressed":
                        meta = addressing.meta(j, to)
                        bus.publish(keys.robot_topic(RUN, rid, "message", to), message(rid, to, j), meta=meta)
                    else:
                        bus.publish(f"commcp/{RUN}/robot/{rid}/message", message(rid, to, j))
            expected = n * m * (n if scheme == "broadcast" else 1)
            for _ in range(200):
                if sum(t.deliveries for t in tallies) >= expected and record.deliveries >= n * m:
                    break
                await asyncio.sleep(0.05)
            await asyncio.sleep(0.3)  # anything beyond what is expected would show up now
        finally:
            for bus in buses:
                await bus.close()
    return tallies, record


async def main(robot_counts: list[int], m: int) -> None:
    print(f"N robots, each sends M = {m} messages to one partner; bytes: key + payload + attachment per delivery")
    head = "| N | scheme | deliveries | expected | per robot | bytes per robot | to another | record |"
    print(head)
    print("|" + "---|" * (head.count("|") - 1))
    for n in robot_counts:
        for scheme in ("broadcast", "addressed"):
            with socket_dir() as sockets:
                tallies, record = await one(local_hub(sockets), n, m, scheme)
            total = sum(t.deliveries for t in tallies)
            expected = n * m * (n if scheme == "broadcast" else 1)
            print(
                f"| {n} | {scheme} | {total} | {expected} | {total / n:.0f} | "
                f"{sum(t.nbytes for t in tallies) / n:,.0f} | {sum(t.foreign for t in tallies)} | "
                f"{record.deliveries}/{n * m} |"
            )


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--robots", type=int, nargs="+", default=[2, 4, 8, 16])
    parser.add_argument("--messages", type=int, default=10)
    args = parser.parse_args()
    asyncio.run(main(args.robots, args.messages))
