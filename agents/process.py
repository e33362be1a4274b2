"""``commcp agent --robot rN``: one robot as its own process on the bus."""

from __future__ import annotations

import argparse
import asyncio
import dataclasses
import logging
from pathlib import Path

import numpy as np

from agents.agent import AgentBrain, Outgoing
from agents.communication import RelevanceJudge
from agents.exploration import Decision
from agents.inbox import Inbox, pack_history, unpack_history
from agents.methods import Method, method
from agents.seeds import derive_seed
from agents.vision import VisionModel
from agents.viz import AgentViz
from commcp_runtime import keys
from commcp_runtime.bus import Bus, BusConfig
from commcp_runtime.config import RunConfig
from commcp_runtime.conformal import Thresholds
from commcp_runtime.errors import BusError, CommCPError
from commcp_runtime.inference import InferenceClient
from commcp_runtime.process import run_async
from commcp_runtime.schema import Action, EpisodeSpec, Observation, SharedAnswer, Status
from commcp_runtime.schema.codec import Message

log = logging.getLogger("agent")
THRESHOLDS_DIR = Path(__file__).resolve().parent / "thresholds"
STEP_ATTEMPTS = 20


def thresholds_path(cfg: RunConfig) -> Path:
    if cfg.conformal.thresholds:
        return Path(cfg.conformal.thresholds)
    mode = "-direct" if cfg.agent.skip_analysis else ""  # one-stage reasoning has its own scores
    return THRESHOLDS_DIR / f"{keys.model_chunk(cfg.models.llm.name)}{mode}.json"


def load_thresholds(cfg: RunConfig, m: Method) -> Thresholds | None:
    if not m.needs_thresholds:
        return None
    path = thresholds_path(cfg)
    if not path.exists():
        raise CommCPError(
            f"method {m.name} needs conformal thresholds for model {cfg.models.llm.name!r}, and {path} does not "
            f"exist. Make one with: commcp calibrate --models.llm.name={cfg.models.llm.name} "
            f"--models.llm.backend={cfg.models.llm.backend} --agent.skip_analysis={cfg.agent.skip_analysis} "
            f"--out {path}"
        )
    th = Thresholds.load(path)
    if th.model != cfg.models.llm.name:
        log.warning("thresholds in %s were calibrated for %r, the LLM is %r", path, th.model, cfg.models.llm.name)
    if (th.eps1_a, th.eps1_b) != (cfg.conformal.eps1_a, cfg.conformal.eps1_b):
        log.warning("thresholds in %s were calibrated at eps1_a %g, eps1_b %g; the config asks for %g, %g "
                    "(re-run `commcp calibrate` to match)", path, th.eps1_a, th.eps1_b,
                    cfg.conformal.eps1_a, cfg.conformal.eps1_b)
    log.info("conformal thresholds A >= %.3f (eps1_a %.2f, n %d), B >= %.3f (eps1_b %.2f, n %d) from %s",
             th.a, th.eps1_a, th.n_a, th.b, th.eps1_b, th.n_b, path.name)
    return th


class AgentProcess:
    def __init__(self, cfg: RunConfig, rid: str, bus: Bus) -> None:
        self.cfg, self.rid, self.bus = cfg, rid, bus
        self.seq = 0
        self.sent: list[bytes] = []  # every publication, by seq, for partners that missed one
        self.inbox = Inbox(rid, cfg.run, self.recover)
        self.viz = AgentViz(cfg, rid)

    def publish(self, topic: str, msg: Message) -> int:
        stamped = dataclasses.replace(msg, seq=self.seq)  # type: ignore[type-var]
        payload = stamped.to_bytes()
        self.sent.append(payload)
        self.bus.publish(keys.robot_topic(self.cfg.run, self.rid, topic), payload, stamped.SCHEMA)
        self.seq += 1
        return self.seq - 1

    async def serve_history(self, _key: str, payload: bytes) -> bytes:
        try:
            first, last = (int(v) for v in payload.decode().split(","))
        except ValueError:
            raise CommCPError(f"history query wants 'first,last' seqs, got {payload[:40]!r}") from None
        return pack_history(self.sent[max(first, 0) : last + 1])

    async def recover(self, sender: str, first: int, last: int) -> list[bytes]:
        key = keys.robot_history(self.cfg.run, sender)
        return unpack_history(await self.bus.query_one(key, f"{first},{last}".encode(), timeout=5.0))

    async def setup(self) -> tuple[EpisodeSpec, AgentBrain]:
        run = self.cfg.run
        self.bus.queryable(keys.robot_history(run, self.rid), self.serve_history)
        self.bus.declare_token(keys.alive_robot(run, self.rid))
        self.bus.subscribe_callback(f"{keys.run_prefix(run)}/robot/*/*", self.inbox.on_sample)
        await self.bus.wait_for_member(keys.alive_sim(run), timeout=120)
        spec = EpisodeSpec.from_bytes(await self.bus.query_one(keys.sim_episode(run), timeout=30))
        if self.rid not in [r.rid for r in spec.robots]:
            raise CommCPError(f"robot {self.rid} is not in episode {run} (robots: {[r.rid for r in spec.robots]})")
        m = method(self.cfg.agent.method)
        return spec, await self._brain(spec, m)

    async def _brain(self, spec: EpisodeSpec, m: Method) -> AgentBrain:
        models, seed = self.cfg.models, derive_seed(self.cfg.seed, self.rid)
        vlm = InferenceClient(self.bus, models.vlm.name, self.cfg.run, self.rid, models.vlm.timeout_s)
        judge = None
        if m.communicate:
            llm = InferenceClient(self.bus, models.llm.name, self.cfg.run, self.rid, models.llm.timeout_s)
            await llm.wait_ready()
            judge = RelevanceJudge(llm, seed, self.cfg.agent.skip_analysis, self.cfg.agent.judge_once)
        await vlm.wait_ready()
        rng = np.random.default_rng(seed)
        return AgentBrain(self.rid, spec, self.cfg.agent, m, VisionModel(vlm, seed, models.vlm.send_image), judge,
                          load_thresholds(self.cfg, m), rng)

    async def step(self, action: Action) -> Observation:
        key = keys.sim_step(self.cfg.run, self.rid)
        for attempt in range(STEP_ATTEMPTS):
            try:
                return Observation.from_bytes(await self.bus.query_one(key, action.to_bytes(),
                                                                       timeout=self.cfg.time.barrier_timeout_s))
            except BusError as exc:
                if "no reply" not in str(exc) and "completion" not in str(exc):
                    raise
                log.info("step %d of %s waiting for the sim (attempt %d): %s", action.seq, self.rid, attempt + 1, exc)
        raise CommCPError(f"the sim host did not answer step {action.seq} of {self.rid}")

    def action(self, seq: int, kind: str, t: float, decision: Decision | None, brain: AgentBrain,
               charged: list[int], comm_seq: int) -> Action:
        goal = decision.goal if decision else (0.0, 0.0)
        yaw = decision.yaw if decision else 0.0
        return Action(run=self.cfg.run, sender=self.rid, seq=seq, sim_time=t, kind=kind, goal=goal, goal_yaw=yaw,
                      answers=brain.book.commit(), message_seqs=tuple(charged), comm_seq=comm_seq)

    def send(self, out: Outgoing) -> list[int]:
        for req in out.free:
            self.publish("request", req)
        return [self.publish("answer" if isinstance(msg, SharedAnswer) else "message", msg)
                for msg in out.charged]

    async def run(self) -> int:
        _spec, brain = await self.setup()
        for req in brain.initial_requests():
            self.publish("request", req)
        obs = await self.step(self.action(0, "observe", 0.0, None, brain, [], self.seq - 1))
        seq = 1
        while True:
            await self._receive(obs, brain)
            kind, decision, charged = await self._decide(obs, brain)
            self.viz.step(obs, brain, decision)
            self.publish("status", self._status(obs, brain, kind == "stop"))
            obs = await self.step(self.action(seq, kind, obs.sim_time, decision, brain, charged, self.seq - 1))
            seq += 1
            if kind == "stop":
                log.info("%s stopped at %.1f s after %d steps, %d messages sent", self.rid, obs.sim_time, seq - 1,
                         brain.messages_sent)
                return 0

    async def _receive(self, obs: Observation, brain: AgentBrain) -> None:
        sim_mode = self.cfg.time.mode == "sim"
        marks = {m.sender: m.seq for m in obs.marks}
        missing = await self.inbox.wait_for(marks, timeout=30.0) if sim_mode else {}
        if missing:
            log.warning("%s: publications up to %s did not arrive within 30 s; going on without them", self.rid,
                        missing)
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
            log.info("%s step %d t=%.1f: %s", self.rid, obs.step, obs.sim_time, decision.reason)
        return "move", decision, charged

    def _status(self, obs: Observation, brain: AgentBrain, done: bool) -> Status:
        own = brain.book.own()
        return Status(run=self.cfg.run, sender=self.rid, seq=0, sim_time=obs.sim_time, step=obs.step,
                      answered=tuple(q.qid for q in own if q.qid in brain.book.accepted),
                      open=tuple(q.qid for q in brain.book.own_open()), done=done, note="")


async def serve_agent(cfg: RunConfig, rid: str) -> int:
    keys.check_chunk(rid, "robot id")
    bus_cfg = BusConfig(mode=cfg.bus.mode, listen=cfg.bus.listen, connect=cfg.bus.connect)
    async with await Bus.open(bus_cfg) as bus:
        code = await AgentProcess(cfg, rid, bus).run()
        await asyncio.sleep(0.2)  # let the last publications leave before the session closes
        return code


def main(args: argparse.Namespace, overrides: list[str]) -> int:
    from commcp_runtime.cli import config_from_args

    cfg = config_from_args(args, overrides)
    return run_async(lambda: serve_agent(cfg, args.robot))
