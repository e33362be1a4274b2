"""A rogue Zenoh client for the deployment tests (``python tests/deploy/rogue.py ...``).

With ``--config`` it presents that certificate (r1's, in the tests), hears the run, then for
``--seconds`` tries what a compromised or malicious peer would: a forged ``SharedAnswer``
for r0's questions published under r0's keys; replays of r1's real seqs under r1's own key
with other letters (an out-of-choice D and a confident A/B), only of seqs r0 has provably
received (:meth:`Rogue.received_by`: a replay of one r0 has not yet received would win,
the documented limit); a forged answer far beyond r1's seq window (dropped unread: it shows
that r1's key reaches r0's inbox); and forged ``stop`` actions with answers queried on
r0's step key at every seq (and on a wildcard step key). It writes what happened as JSON
to ``--out``: whether the session opened, what it heard, which seqs it replayed, how many
forged step queries got a reply, whether an allowed query (the episode) worked.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import sys
from pathlib import Path
from typing import Any

from agents.seqranges import SEQ_WINDOW
from commcp_runtime import keys
from commcp_runtime.bus import Bus, BusConfig, Sample
from commcp_runtime.errors import CommCPError
from commcp_runtime.schema import Action, AnswerRecord, EpisodeSpec, SharedAnswer
from commcp_runtime.schema.publications import decode_any


def forged_answer(run: str, sender: str, seq: int, qid: str, owner: str, letter: str) -> bytes:
    return SharedAnswer(
        run=run, sender=sender, seq=seq, sim_time=0.0, owner=owner, qid=qid, letter=letter,
        confidence=0.99, probabilities=(0.99, 0.01), relevance=0.9,
    ).to_bytes()  # fmt: skip


def forged_stop(run: str, seq: int, spec: EpisodeSpec | None) -> bytes:
    answers = tuple(
        AnswerRecord(qid=q.qid, letter="B", answered_by="r0", confidence=0.99)
        for q in (spec.questions if spec else ())
        if q.owner == "r0"
    )
    return Action(
        run=run, sender="r0", seq=seq, sim_time=0.0, kind="stop", goal=(0.0, 0.0), goal_yaw=0.0,
        answers=answers, message_seqs=(), comm_seq=-1,
    ).to_bytes()  # fmt: skip


SETTLED_S = 5.0  # sim seconds: 5 times a message's visibility delay at the default message rate (1 / s)


class Rogue:
    def __init__(self, bus: Bus, run: str) -> None:
        self.bus, self.run = bus, run
        self.heard: dict[str, int] = {}  # robot -> highest seq heard
        self.times: dict[str, list[tuple[float, int]]] = {}  # robot -> (sim time, seq) of each heard
        self.report: dict[str, Any] = {"opened": True, "published": 0, "step_replies_ok": 0, "step_refusals": 0}

    def on_sample(self, sample: Sample) -> None:
        with contextlib.suppress(CommCPError):
            msg = decode_any(sample.payload)
            rid = keys.robot_of_key(sample.key)
            self.heard[rid] = max(self.heard.get(rid, -1), getattr(msg, "seq", -1))
            self.times.setdefault(rid, []).append((float(getattr(msg, "sim_time", 0.0)), getattr(msg, "seq", -1)))

    def received_by(self, sender: str, receiver: str) -> int:
        """The highest seq of ``sender`` that ``receiver`` has provably received (-1 when none).

        By the time contract, a robot that publishes at sim time T has used every publication
        visible before T; one is visible at most 1 / message_rate after its own time. A seq
        published ``SETTLED_S`` before the receiver's latest publication is therefore in the
        receiver's inbox, and a replay of it must lose. A replay of a seq the receiver has
        not yet received (it missed it live and has yet to recover it) would arrive first and
        win: the documented limit of what the application can tell apart (docs/security.md)."""
        now = max((t for t, _ in self.times.get(receiver, [])), default=-1.0)
        return max((seq for t, seq in self.times.get(sender, []) if t + SETTLED_S < now), default=-1)

    async def spec(self) -> EpisodeSpec | None:
        try:
            spec = EpisodeSpec.from_bytes(await self.bus.query_one(keys.sim_episode(self.run), timeout=5.0))
        except CommCPError as exc:
            self.report["episode_error"] = str(exc)
            return None
        self.report["episode_ok"] = True
        return spec

    async def forge_answers(self, spec: EpisodeSpec | None) -> None:
        owned = [q for q in (spec.questions if spec else ()) if q.owner == "r0"]
        for q in owned:
            r0_next, r1_last = self.heard.get("r0", -1) + 1, self.received_by("r1", "r0")
            # under r0's keys (denied by the router's access control)
            for seq in (r0_next, r0_next + 1):
                self.bus.publish(
                    keys.robot_topic(self.run, "r0", "answer", "r0"),
                    forged_answer(self.run, "r0", seq, q.qid, "r0", "A"),
                )
            # r1's real seq again under r1's own key (allowed by the router: the inbox drops it)
            if r1_last >= 0:
                self.report["replayed"] = [*self.report.get("replayed", []), r1_last]
            for letter in ("D", "A", "B"):
                if r1_last >= 0:
                    self.bus.publish(
                        keys.robot_topic(self.run, "r1", "answer", "r0"),  # addressed to the owner
                        forged_answer(self.run, "r1", r1_last, q.qid, "r0", letter),
                    )
            # and far beyond r1's window (evidence that r1's key reaches r0's inbox, which drops it unread)
            far = self.heard.get("r1", -1) + 2 * SEQ_WINDOW
            self.bus.publish(
                keys.robot_topic(self.run, "r1", "answer", "r0"), forged_answer(self.run, "r1", far, q.qid, "r0", "A")
            )
            self.report["published"] += 6

    async def forge_steps(self, spec: EpisodeSpec | None, top: int, end: float) -> None:
        targets = [keys.sim_step(self.run, "r0"), f"{keys.run_prefix(self.run)}/sim/robot/*/step"]
        for seq in range(top):
            if asyncio.get_running_loop().time() > end:
                return
            self.report["step_queries"] = self.report.get("step_queries", 0) + len(targets)
            for key in targets:
                replies = await self.bus.query(key, forged_stop(self.run, seq, spec), timeout=1.0)
                self.report["step_replies_ok"] += sum(r.ok for r in replies)
                self.report["step_refusals"] += sum(not r.ok for r in replies)


async def attack(args: argparse.Namespace) -> dict[str, Any]:
    config = BusConfig(
        mode="client", connect=(args.endpoint,), zenoh_config=args.config, connect_timeout_s=args.connect_s
    )
    try:
        bus = await Bus.open(config)
    except CommCPError as exc:
        return {"opened": False, "error": str(exc)}
    async with bus:
        rogue = Rogue(bus, args.run)
        for key in keys.robot_inbox(args.run, "r1"):  # what r1's certificate may hear
            bus.subscribe_callback(key, rogue.on_sample)
        loop = asyncio.get_running_loop()
        deadline = loop.time() + args.wait_s
        while len(rogue.heard) < 2 and loop.time() < deadline:
            await asyncio.sleep(0.2)
        rogue.report["heard_before"] = dict(rogue.heard)
        spec = await rogue.spec()
        end = loop.time() + args.seconds
        while loop.time() < end:
            await rogue.forge_answers(spec)
            await rogue.forge_steps(spec, 400, end)
            await asyncio.sleep(0.5)
        rogue.report["heard"] = dict(rogue.heard)
        return rogue.report


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--endpoint", required=True)
    parser.add_argument("--config", default="")
    parser.add_argument("--run", required=True)
    parser.add_argument("--out", required=True)
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--wait-s", type=float, default=60.0)
    parser.add_argument("--connect-s", type=float, default=5.0)
    args = parser.parse_args()
    report = asyncio.run(attack(args))
    Path(args.out).write_text(json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
