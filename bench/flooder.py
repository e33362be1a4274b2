"""A hostile peer for ``bench/bench_hostile.py``: forged publications as one robot, to another.

Usage: python bench/flooder.py --endpoint ENDPOINT --run RUN --attack skip|future|window|replay
       [--as r1] [--to r0] [--rate 1400] [--count 0] [--message-bytes 41000] [--out REPORT.json]

It opens a Zenoh session of its own in peer mode, connected to ``ENDPOINT`` (the sim host's
endpoint of a local ``commcp up``; no multicast), hears the run's status and requests, and
once the target robot (``--to``) has published it publishes, as robot ``--as`` (under its
keys, with its name as the payload's ``sender``: what a holder of that robot's certificate,
or any peer of a run without the secure profile, can send), at most ``--rate`` publications a
second until ``--count`` are out or it is stopped (SIGINT / SIGTERM):

* ``skip``: ``Status`` publications on ``robot/<as>/status`` at seq ``1e9 + k x 70,000``,
  whose meta (the send stamp's suffix, a ``PublicationMeta`` whose ``prev`` is 65,537 below)
  claims the 65,536 seqs below each were not for the receiver;
* ``future``: valid ``CalibratedMessage`` publications of about ``--message-bytes`` (186
  objects twice and a 4 kB text: 41 kB) on ``robot/<as>/message/<to>`` at seq ``1e9 + k``;
* ``window``: the same messages at seqs inside every receiver's window (10,000 to 16,383,
  above any seq an episode's robot reaches, below ``SEQ_WINDOW``), each seq once, then the
  same ones again: what is not dropped at once but held;
* ``replay``: byte-for-byte copies (key, payload, meta) of the last 64 publications the
  robot ``--as`` really made for ``--to`` (a duplicate-seq flood: every one a seq the
  receiver has, or will have, from the robot itself).

The report (JSON, ``--out``): the attack, publications made, seconds from the first to the
last, their rate, bytes per publication, the seqs used, and whether the target was heard.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import sys
import time
from collections import deque
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from commcp_runtime import keys  # noqa: E402
from commcp_runtime.bus import Bus, BusConfig, Sample  # noqa: E402
from commcp_runtime.errors import CommCPError  # noqa: E402
from commcp_runtime.process import run_async, setup_logging  # noqa: E402
from commcp_runtime.schema import CalibratedMessage, PublicationMeta, SeenObject, Status  # noqa: E402

ATTACKS = ("skip", "future", "window", "replay")
FAR = 10**9  # far beyond any receiver's window
SKIP_STRIDE, SKIP_CLAIM = 70_000, 65_536  # the skip flood
WINDOW_SEQS = (10_000, 16_384)  # inside a receiver's window from the start, past an episode's seqs
REPLAY_RING = 64
BATCH_S = 0.01  # the rate is kept per 10 ms


def status(run: str, sender: str, seq: int) -> bytes:
    return Status(run=run, sender=sender, seq=seq, sim_time=0.0, step=0, answered=(), open=(), note="").to_bytes()


def message(run: str, sender: str, to: str, seq: int, objects: int) -> bytes:
    """A valid calibrated message with ``objects`` objects in each list and a 4 kB text."""
    objs = tuple(
        SeenObject(category="television", colour="red", position=(1.25, 2.5), probability=0.9, instance_id=i)
        for i in range(objects)
    )
    return CalibratedMessage(
        run=run, sender=sender, seq=seq, sim_time=10.0, recipient=to, qid="q0", target="television",
        relevant=objs, possible_targets=objs, position=(0.0, 0.0), text="x" * 4096, filter="conformal",
    ).to_bytes()  # fmt: skip


class Template:
    """A payload encoded once, its seq rewritten in place (same number of digits) for each publication."""

    def __init__(self, payload: bytes, seq: int) -> None:
        self.mark = f'"seq":{seq},'.encode()
        if payload.count(self.mark) != 1:
            raise CommCPError(f"template: seq {seq} is not found exactly once in the payload")
        self.head, _, self.tail = payload.partition(self.mark)
        self.digits = len(str(seq))

    def at(self, seq: int) -> bytes:
        if len(str(seq)) != self.digits:
            raise CommCPError(f"template: seq {seq} has not {self.digits} digits")
        return self.head + f'"seq":{seq},'.encode() + self.tail


def objects_for(size: int) -> int:
    """How many objects a message of about ``size`` bytes holds (each list)."""
    small, large = len(message("run", "r1", "r0", FAR, 10)), len(message("run", "r1", "r0", FAR, 110))
    per = (large - small) / 100
    return max(1, round(10 + (size - small) / per))


class Flooder:
    def __init__(self, bus: Bus, args: argparse.Namespace) -> None:
        self.bus, self.args = bus, args
        self.heard_target = asyncio.Event()
        self.ring: deque[tuple[str, bytes, bytes]] = deque(maxlen=REPLAY_RING)
        self.published = 0
        self.bytes = 0
        self.first_at = self.last_at = 0.0
        self.seqs: list[int] = []  # first and last seq used
        self.stop = asyncio.Event()

    def on_sample(self, sample: Sample) -> None:
        rid = keys.robot_of_key(sample.key)
        if rid == self.args.to:
            self.heard_target.set()
        elif rid == self.args.as_robot and keys.receiver_of_key(sample.key) in (None, self.args.to):
            self.ring.append((sample.key, sample.payload, sample.meta))

    def listen(self) -> None:
        run, me, to = self.args.run, self.args.as_robot, self.args.to
        for topic in ("status", "request"):
            self.bus.subscribe_callback(keys.robot_topic_all(run, topic), self.on_sample)
        for topic in ("message", "answer"):
            self.bus.subscribe_callback(f"{keys.run_prefix(run)}/robot/{me}/{topic}/{to}", self.on_sample)

    def publications(self) -> Any:
        """(key, payload, meta) for publication k = 0, 1, ..."""
        run, me, to, attack = self.args.run, self.args.as_robot, self.args.to, self.args.attack
        if attack == "skip":
            template = Template(status(run, me, FAR), FAR)
            key = keys.robot_topic(run, me, "status")
            k = 0
            while True:
                seq = FAR + k * SKIP_STRIDE
                yield key, template.at(seq), PublicationMeta(prev=seq - SKIP_CLAIM - 1).to_bytes(), seq
                k += 1
        elif attack in ("future", "window"):
            first, end = (FAR, 10 * FAR) if attack == "future" else WINDOW_SEQS
            template = Template(message(run, me, to, first, objects_for(self.args.message_bytes)), first)
            key = keys.robot_topic(run, me, "message", to)
            k = 0
            while True:
                seq = first + k % (end - first)
                yield key, template.at(seq), PublicationMeta(prev=seq - 1).to_bytes(), seq
                k += 1
        else:
            k = 0
            while True:
                key, payload, meta = self.ring[k % len(self.ring)]
                yield key, payload, meta, -1
                k += 1

    async def flood(self) -> None:
        loop = asyncio.get_running_loop()
        if self.args.attack == "replay":
            while not self.ring:
                await asyncio.sleep(0.05)
        per_batch = max(1, round(self.args.rate * BATCH_S))
        started = loop.time()
        source = self.publications()
        self.first_at = time.monotonic()
        while not self.stop.is_set() and (self.args.count <= 0 or self.published < self.args.count):
            for _ in range(per_batch):
                key, payload, meta, seq = next(source)
                self.bus.publish(key, payload, meta=meta)
                self.published += 1
                self.bytes += len(payload)
                if seq >= 0:
                    self.seqs = [self.seqs[0] if self.seqs else seq, seq]
                if self.args.count > 0 and self.published >= self.args.count:
                    break
            self.last_at = time.monotonic()
            due = started + self.published / self.args.rate
            await asyncio.sleep(max(0.0, due - loop.time()))

    def report(self) -> dict[str, Any]:
        seconds = max(self.last_at - self.first_at, 1e-9) if self.published else 0.0
        return {
            "attack": self.args.attack,
            "as": self.args.as_robot,
            "to": self.args.to,
            "heard_target": self.heard_target.is_set(),
            "published": self.published,
            "seconds": round(seconds, 3),
            "rate_per_s": round(self.published / seconds, 1) if self.published else 0.0,
            "bytes_each": round(self.bytes / self.published) if self.published else 0,
            "seqs": self.seqs,
        }


async def attack(args: argparse.Namespace, report: dict[str, Any]) -> int:
    config = BusConfig(mode="peer", listen=(), connect=(args.endpoint,), connect_timeout_s=args.connect_s)
    async with await Bus.open(config) as bus:
        flooder = Flooder(bus, args)
        flooder.listen()
        try:
            await asyncio.wait_for(flooder.heard_target.wait(), args.wait_s)
            await flooder.flood()
        except TimeoutError:
            pass
        finally:
            report.update(flooder.report())
            Path(args.out).write_text(json.dumps(report, indent=1))
    return 0


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--endpoint", required=True, help="the run's endpoint (the sim host's --listen)")
    parser.add_argument("--run", required=True)
    parser.add_argument("--attack", choices=ATTACKS, required=True)
    parser.add_argument("--as", dest="as_robot", default="r1", help="the robot spoken for (default r1)")
    parser.add_argument("--to", default="r0", help="the robot attacked (default r0)")
    parser.add_argument("--rate", type=float, default=1400.0, help="publications per second at most (default 1400)")
    parser.add_argument("--count", type=int, default=0, help="publications in all (0: until stopped)")
    parser.add_argument("--message-bytes", type=int, default=41_000, help="size of a future/window message")
    parser.add_argument("--wait-s", type=float, default=120.0, help="how long to wait for the target to publish")
    parser.add_argument("--connect-s", type=float, default=30.0)
    parser.add_argument("--out", default="flood.json", help="where the report goes")
    args = parser.parse_args(argv)
    if args.rate <= 0:
        parser.error("--rate must be > 0")
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    setup_logging("WARNING", "flooder")
    report: dict[str, Any] = {}
    return run_async(lambda: attack(args, report))


if __name__ == "__main__":
    sys.exit(main())
