"""``commcp agent --robot rN``: one robot as its own process on the bus.

A restarted agent (same argv) asks the sim what it knows of its robot (``rejoin``) and,
if the robot has acted, takes over where it was: own publications (seq numbering and the
``history`` it serves), committed answers, the latest observation, and its maps rebuilt
from its past observations re-rendered by the sim. The agent watches ``alive/sim`` and
stops with exit code 2 and one line when the sim host is gone. See docs/architecture.md,
"Faults".
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import logging
import secrets

from agents.agent import AgentBrain, Outgoing
from agents.communication import RelevanceJudge
from agents.conformal import Thresholds
from agents.exploration import Decision
from agents.inbox import Inbox, Recovered, dropped_line
from agents.methods import Method, method
from agents.perception import Perceiver, needs_images
from agents.publication_log import PublicationLog
from agents.rejoin import log_rejoined, orphans, recover_everything, resume_action
from agents.seeds import Streams
from agents.sim_link import SimLink
from agents.threshold_files import load_thresholds
from agents.vision import VisionModel
from agents.viz import AgentViz
from commcp_runtime import keys
from commcp_runtime.bus import Bus
from commcp_runtime.config import RunConfig
from commcp_runtime.errors import BusError, CommCPError, SchemaError
from commcp_runtime.inference import InferenceClient
from commcp_runtime.process import run_async
from commcp_runtime.schema import (
    Action,
    Envelope,
    EpisodeSpec,
    Observation,
    Rejoin,
    SharedAnswer,
    Status,
)
from commcp_runtime.schema.codec import Message
from commcp_runtime.schema.publications import unpack_history_skips
from commcp_runtime.schema.transport import HistoryQuery, RejoinQuery
from commcp_runtime.wording import counted

log = logging.getLogger("agent")
# What a quiet run still prints (`commcp up` without -v runs agents at --log-level=WARNING):
# progress after 25, 50, 100, ... steps, and where the robot stopped.
progress = logging.getLogger("agent.progress")
PROGRESS_STEPS = frozenset(25 * 2**k for k in range(16))


def agent_streams(spec: EpisodeSpec, cfg: RunConfig, rid: str) -> Streams:
    """A robot's random numbers, keyed by (scene, seed, robot) and never by the method, so
    that methods on the same scene and seed share their randomness (common random numbers)."""
    return Streams(spec.scene_id, cfg.seed, rid)


class AgentProcess:
    def __init__(self, cfg: RunConfig, rid: str, bus: Bus, thresholds: Thresholds | None = None) -> None:
        self.cfg, self.rid, self.bus = cfg, rid, bus
        self._images = needs_images(cfg)  # ask the sim for RGB and instance images only if read
        self.log = PublicationLog(cfg.run, rid)  # own publications: seqs, addressing, history
        self.instance = secrets.token_hex(8)  # this process, for the sim to tell a restart (sim_host.rejoin)
        self.inbox = Inbox(rid, cfg.run, self.recover)
        self.viz = AgentViz(cfg, rid)
        self.thresholds = thresholds  # read before the bus opens: a bad file fails at once
        self.sim = SimLink(cfg, rid, bus)
        self._carry: list[int] = []  # charged seqs a crashed predecessor sent but never reported
        self._clients: dict[str, InferenceClient] = {}  # role -> client, for the end-of-run figures

    @property
    def seq(self) -> int:
        """The next own publication's seq."""
        return self.log.seq

    def publish(self, topic: str, msg: Message) -> int:
        out = self.log.stamp(topic, msg)
        self.bus.publish(out.key, out.payload, out.schema, meta=out.meta)
        return out.seq

    async def serve_history(self, key: str, payload: bytes) -> bytes:
        """Own publications for the robot the query's key names (:meth:`PublicationLog.history`)."""
        query = HistoryQuery.from_bytes(payload)
        return self.log.history(keys.history_asker(key), query.first, query.last)

    async def recover(self, sender: str, first: int, last: int) -> Recovered:
        """A partner's publications ``first..last`` for this robot (and the seqs that were not
        for it): from its own ``history``, and what that lacks from the sim host's record of
        them. The partner may be gone (finished, being restarted), or restarted and still
        waiting for its rejoin reply: then its history is empty, while its step in flight,
        which the rejoin waits for, may wait for us."""
        span = HistoryQuery(first=first, last=last).to_bytes()
        payloads: list[bytes] = []
        skipped: list[int] = []
        try:
            payloads, skipped = unpack_history_skips(
                await self.bus.query_one(keys.robot_history(self.cfg.run, sender, self.rid), span, timeout=5.0)
            )
        except (BusError, SchemaError) as exc:  # none, or no History: the record has them
            log.info("%s's history did not answer (%s); asking the sim host's record", sender, exc)
        if len(payloads) + len(skipped) > last - first:
            return payloads, skipped
        record, record_skipped = unpack_history_skips(
            await self.bus.query_one(keys.sim_history(self.cfg.run, sender, self.rid), span, timeout=5.0)
        )
        return [*payloads, *record], [*skipped, *record_skipped]

    def listen(self) -> None:
        """Serve its history; hear partners' requests and status and what is addressed to it."""
        self.bus.queryable(keys.robot_history_all(self.cfg.run, self.rid), self.serve_history)
        for key in keys.robot_inbox(self.cfg.run, self.rid):
            self.bus.subscribe_callback(key, self.inbox.on_sample)

    async def setup(self) -> tuple[EpisodeSpec, Rejoin, AgentBrain]:
        run = self.cfg.run
        self.listen()
        self.bus.declare_token(keys.alive_robot(run, self.rid))
        await self.sim.connect()
        spec = EpisodeSpec.from_bytes(await self.bus.query_one(keys.sim_episode(run), timeout=30))
        if self.rid not in [r.rid for r in spec.robots]:
            raise CommCPError(f"robot {self.rid} is not in episode {run} (robots: {[r.rid for r in spec.robots]})")
        self.inbox.expect(spec.questions, [r.rid for r in spec.robots])
        asked = RejoinQuery(instance=self.instance).to_bytes()
        rejoin = Rejoin.from_bytes(await self.sim.ask(keys.sim_rejoin(run, self.rid), asked, "the rejoin query"))
        m = method(self.cfg.agent.method)
        return spec, rejoin, await self._brain(spec, m)

    async def _brain(self, spec: EpisodeSpec, m: Method) -> AgentBrain:
        streams = agent_streams(spec, self.cfg, self.rid)
        models, seed = self.cfg.models, streams.seed_for("models")
        vlm = InferenceClient(
            self.bus,
            models.vlm.name,
            self.cfg.run,
            self.rid,
            models.vlm.timeout_s,
            replica_wait_s=models.vlm.replica_wait_s,
        )
        self._clients["vlm"] = vlm
        judge = None
        if m.communicate:
            llm = InferenceClient(
                self.bus,
                models.llm.name,
                self.cfg.run,
                self.rid,
                models.llm.timeout_s,
                replica_wait_s=models.llm.replica_wait_s,
            )
            self._clients["llm"] = llm
            await llm.wait_ready(models.llm.replica_wait_s)  # a model that loads slowly (vLLM) is waited for
            judge = RelevanceJudge.for_agent(llm, seed, self.cfg.agent)
        await vlm.wait_ready(models.vlm.replica_wait_s)
        vision = VisionModel(vlm, seed, models.vlm.send_image, spec.scene_id)
        perceiver = Perceiver(vision) if self.cfg.agent.perception == "vlm" else None
        return AgentBrain(
            self.rid,
            spec,
            self.cfg.agent,
            m,
            vision,
            judge,
            self.thresholds if self.thresholds is not None else load_thresholds(self.cfg, m),
            streams,
            perceiver=perceiver,
        )

    def action(
        self,
        seq: int,
        kind: str,
        t: float,
        decision: Decision | None,
        brain: AgentBrain,
        charged: list[int],
        comm_seq: int,
    ) -> Action:
        goal = decision.goal if decision else (0.0, 0.0)
        with_messages = decision.with_messages if decision else False
        changed = decision.changed if decision else False
        yaw = decision.yaw if decision else 0.0
        charged, self._carry = sorted({*self._carry, *charged}), []
        return Action(
            run=self.cfg.run,
            sender=self.rid,
            seq=seq,
            sim_time=t,
            kind=kind,
            goal=goal,
            goal_yaw=yaw,
            answers=brain.book.commit(),
            message_seqs=tuple(charged),
            comm_seq=comm_seq,
            answer_seqs=tuple(s for s in charged if s in self.log.answer_seqs),
            frontier_with_messages=with_messages,
            frontier_changed=changed,
            images=self._images,
        )

    def send(self, out: Outgoing) -> list[int]:
        for req in out.free:
            self.publish("request", req)
        return [self.publish("answer" if isinstance(msg, SharedAnswer) else "message", msg) for msg in out.charged]

    async def run(self) -> int:
        """The robot's episode; stops with ``agents.sim_link.SimGone`` as soon as the sim host vanishes."""
        main = asyncio.ensure_future(self._episode())
        gone = asyncio.ensure_future(self.sim.gone.wait())
        try:
            await asyncio.wait({main, gone}, return_when=asyncio.FIRST_COMPLETED)
            if not main.done():
                main.cancel()
                with contextlib.suppress(asyncio.CancelledError, Exception):
                    await main
                raise self.sim.error()
            return main.result()
        finally:
            for task in (main, gone):
                task.cancel()

    async def _episode(self) -> int:
        if logging.getLogger().level == logging.WARNING:  # quiet, not silent: progress still shows
            progress.setLevel(logging.INFO)
        _spec, rejoin, brain = await self.setup()
        own = self._restore_publications(rejoin)
        if rejoin.state == "finished":
            log.info("%s already stopped in run %s: nothing to do", self.rid, self.cfg.run)
            return 0
        if rejoin.state == "lost":
            raise CommCPError(
                f"robot {self.rid} was retired as lost from run {self.cfg.run} ({rejoin.reason}); it cannot rejoin"
            )
        if rejoin.state == "rejoin":
            obs = await self._take_over(rejoin, own, brain)
            seq = rejoin.next_seq
        else:
            for req in brain.initial_requests():
                self.publish("request", req)
            obs = await self.sim.step(self.action(0, "observe", 0.0, None, brain, [], self.seq - 1))
            seq = 1
        while True:
            await self._receive(obs, brain)
            kind, decision, charged = await self._decide(obs, brain)
            self.viz.step(obs, brain, decision)
            self.publish("status", self._status(obs, brain, kind == "stop"))
            obs = await self.sim.step(self.action(seq, kind, obs.sim_time, decision, brain, charged, self.seq - 1))
            seq += 1
            if kind == "stop" or seq - 1 in PROGRESS_STEPS:
                self._progress(obs, brain, seq - 1, kind == "stop")
            if kind == "stop":
                self._log_figures()
                self._log_drops()
                return 0

    def _progress(self, obs: Observation, brain: AgentBrain, steps: int, stopped: bool) -> None:
        """The line a quiet run prints: how far the robot is, or where it stopped."""
        if stopped:
            sent, shared = counted(brain.messages_sent, "message"), counted(brain.answers_shared, "answer")
            progress.info(
                "%s stopped at %.1f s after %s, %s sent, %s shared",
                self.rid,
                obs.sim_time,
                counted(steps, "step"),
                sent,
                shared,
            )
            return
        own = brain.book.own()
        done = len(own) - len(brain.book.own_open())
        messages = counted(brain.messages_sent, "message")
        progress.info(
            "%s at %.1f s, step %d: %d/%d own questions answered, %s sent",
            self.rid,
            obs.sim_time,
            steps,
            done,
            len(own),
            messages,
        )

    def _log_figures(self) -> None:
        """Where time went: the bus latency of partners' publications, each model's queue and
        round trip (one line, read by ``bench/bench_scale.py``)."""
        models = "; ".join(f"{role} {client.figures()}" for role, client in sorted(self._clients.items()))
        log.info("%s figures: bus latency %s; %s", self.rid, self.inbox.latency.summary_ms(), models)

    def _log_drops(self) -> None:
        """One line, in a quiet run too, when anything was dropped (read by bench_hostile)."""
        line = dropped_line(self.inbox.counts, self.bus.overrun)
        if line:
            progress.info("%s dropped %s", self.rid, line)

    # --- rejoining ------------------------------------------------------------------------

    def _restore_publications(self, rejoin: Rejoin) -> list[tuple[int, Envelope]]:
        """Own publications the sim recorded: served again as history, seq numbering goes on after them."""
        own = self.log.restore(rejoin)
        if own:
            log.info("%s: %d own publications restored from the sim (seq goes on at %d)", self.rid, len(own), self.seq)
        return own

    async def _take_over(self, rejoin: Rejoin, own: list[tuple[int, Envelope]], brain: AgentBrain) -> Observation:
        """Restore the brain, get the latest observation again and re-live the past ones."""
        brain.restore(rejoin.answers, [m for _, m in own], rejoin.sim_time)
        self._carry = orphans(rejoin, own)
        latest = await self.sim.step(resume_action(self.cfg.run, self.rid, rejoin))
        past = len(rejoin.views) - 1
        if past:
            log.info("%s: re-living %d past views into its maps", self.rid, past)
        await brain.replay(self.sim.past_views(past))
        if self.cfg.time.mode == "realtime":  # no marks to recover by: ask partners for everything
            await recover_everything(self.rid, brain.spec, self.recover, self.inbox)
        log_rejoined(self.rid, self.cfg.run, rejoin, latest, len(own))
        return latest

    async def _receive(self, obs: Observation, brain: AgentBrain) -> None:
        sim_mode = self.cfg.time.mode == "sim"
        marks = {m.sender: m.seq for m in obs.marks}
        if sim_mode:
            limit = self.cfg.time.publication_timeout_s
            if await self.inbox.wait_for(marks, timeout=limit):
                raise CommCPError(
                    f"{self.rid}: publications never arrived within {limit:g} s "
                    f"(time.publication_timeout_s): {self.inbox.describe(marks)}; step {obs.step} "
                    "cannot go on without them"
                )
        publications = self.inbox.take(marks if sim_mode else None)
        self.viz.received(publications, obs)
        brain.receive(publications, obs.sim_time)

    async def _decide(self, obs: Observation, brain: AgentBrain) -> tuple[str, Decision | None, list[int]]:
        if obs.done:
            forced = brain.book.force_open(obs.sim_time)
            log.info("%s: %s; forced answers for %s", self.rid, obs.reason or "done", forced or "none")
            return "stop", None, []
        decision, out = await brain.think(obs)
        charged = self.send(out)
        self.viz.sent(out, obs)
        if not brain.book.own_open():
            log.info("%s: all own questions answered at %.1f s", self.rid, obs.sim_time)
            return "stop", None, charged
        if decision.kind == "exhausted":
            forced = brain.book.force_open(obs.sim_time)
            log.info("%s: %s; forced answers for %s", self.rid, decision.reason, forced)
            return "stop", None, charged
        if self.cfg.agent.log_decisions:
            x, y, _ = obs.pose
            moved = " (last move blocked)" if obs.blocked else ""
            log.info(
                "%s step %d t=%.1f at (%.1f, %.1f)%s: %s",
                self.rid,
                obs.step,
                obs.sim_time,
                x,
                y,
                moved,
                decision.reason,
            )
        return "move", decision, charged

    def _status(self, obs: Observation, brain: AgentBrain, done: bool) -> Status:
        own = brain.book.own()
        return Status(
            run=self.cfg.run,
            sender=self.rid,
            seq=0,
            sim_time=obs.sim_time,
            step=obs.step,
            answered=tuple(q.qid for q in own if q.qid in brain.book.accepted),
            open=tuple(q.qid for q in brain.book.own_open()),
            done=done,
            note="",
        )


async def serve_agent(cfg: RunConfig, rid: str) -> int:
    keys.check_chunk(rid, "robot id")
    thresholds = load_thresholds(cfg, method(cfg.agent.method))
    bus_cfg = cfg.bus
    async with await Bus.open(bus_cfg) as bus:
        code = await AgentProcess(cfg, rid, bus, thresholds).run()
        await asyncio.sleep(0.2)  # let the last publications leave before the session closes
        return code


def main(args: argparse.Namespace, overrides: list[str]) -> int:
    from commcp_runtime.command import config_from_args

    cfg = config_from_args(args, overrides)
    return run_async(lambda: serve_agent(cfg, args.robot))
