"""No key an agent may read carries the ground truth (issue 28).

Every key the access control lets a robot read (its queries' replies, what it subscribes
to) is mapped to the messages served there; none of them, nested records included, has a
ground-truth field, and a real episode's spec, as the sim host serves it, has none either.
The answer key and the results hold the truth: no robot may read them, the worker alone
may ask the answer key."""

from __future__ import annotations

import dataclasses
import types
import typing
from typing import Any

import zenoh

from commcp_apps.deploy.acl import access_control
from commcp_runtime import keys
from commcp_runtime.config import load_config
from commcp_runtime.schema import (
    AnswerKey,
    CalibratedMessage,
    ChoiceBatchReply,
    ChoiceReply,
    EpisodeResult,
    EpisodeSpec,
    GenerateReply,
    GroundedQuestion,
    Observation,
    QuestionResult,
    Record,
    Rejoin,
    Request,
    RoomObjects,
    SharedAnswer,
    Status,
)
from commcp_runtime.schema.codec import to_json
from sim_host.loading import load_world
from sim_host.spec import answer_key, episode_spec

from .test_secure_profile import allowed

TRUTH_FIELDS = frozenset({"evidence_ids", "correct_letter", "truth", "correct", "answer_key"})
TRUTH_RECORDS = (GroundedQuestion, AnswerKey, RoomObjects, QuestionResult)  # the truth's own records
RUN = "truth-run"
HISTORY = (Request, CalibratedMessage, SharedAnswer, Status)  # what a history reply packs
READABLE: dict[str, tuple[type[Record], ...]] = {  # every key expression a robot reads: what it holds
    "sim/episode": (EpisodeSpec,),
    "sim/robot/r0/step": (Observation,),
    "sim/robot/r0/rejoin": (Rejoin, *HISTORY),
    "sim/robot/r0/view": (Observation,),
    "sim/robot/*/history/r0": HISTORY,
    "robot/*/history/r0": HISTORY,
    "robot/*/request": (Request,),
    "robot/*/status": (Status,),
    "robot/*/message/r0": (CalibratedMessage,),
    "robot/*/answer/r0": (SharedAnswer,),
}
INFERENCE = (ChoiceReply, ChoiceBatchReply, GenerateReply)


def _records(tp: Any) -> list[type[Record]]:
    """The record types a field's annotation names (through tuples and optionals)."""
    if isinstance(tp, type) and issubclass(tp, Record):
        return [tp]
    if typing.get_origin(tp) in (tuple, typing.Union, types.UnionType):
        return [r for arg in typing.get_args(tp) for r in _records(arg)]
    return []


def truth_fields(cls: type[Any], seen: set[type[Any]] | None = None) -> set[str]:
    """Every ground-truth field name of ``cls`` and of the records it nests, as ``Class.field``."""
    seen = set() if seen is None else seen
    if cls in seen:
        return set()
    seen.add(cls)
    hints = typing.get_type_hints(cls)
    found = {f"{cls.__name__}.{f.name}" for f in dataclasses.fields(cls) if f.name in TRUTH_FIELDS}
    found |= {cls.__name__} if cls in TRUTH_RECORDS else set()
    for f in dataclasses.fields(cls):
        for nested in _records(hints[f.name]):
            found |= truth_fields(nested, seen)
    return found


def json_keys(value: Any) -> set[str]:
    if isinstance(value, dict):
        return set(value) | {k for v in value.values() for k in json_keys(v)}
    if isinstance(value, list):
        return {k for v in value for k in json_keys(v)}
    return set()


def robot_readable(acl: dict[str, Any]) -> list[str]:
    """The key expressions of r0's rules that let it read something (queries, subscriptions)."""
    rules = {r["id"]: r for r in acl["rules"]}
    policy = next(p for p in acl["policies"] if "r0" in p["subjects"])
    return sorted(
        {k for rid in policy["rules"] for k in rules[rid]["key_exprs"] if rid.endswith(("-ask", "-subscribe"))}
    )


def test_the_walker_finds_truth_where_it_is() -> None:
    """The check can fail: the sim's own records hold the truth."""
    assert "GroundedQuestion.evidence_ids" in truth_fields(GroundedQuestion)
    assert "QuestionResult.correct_letter" in truth_fields(EpisodeResult)
    assert "RoomObjects" in truth_fields(AnswerKey)


def test_every_key_a_robot_reads_is_known_and_carries_no_truth() -> None:
    acl = access_control(["r0", "r1"], RUN)
    prefix = f"{keys.run_prefix(RUN)}/"
    known = {prefix + k for k in READABLE} | {"commcp/infer/**"}
    readable = [k for k in robot_readable(acl) if "/alive/" not in k]
    assert set(readable) <= known, f"a readable key with no entry here: {set(readable) - known}"
    for key, classes in READABLE.items():
        for cls in classes:
            assert not truth_fields(cls), f"{key}: {cls.__name__} carries {truth_fields(cls)}"
    for cls in INFERENCE:
        assert not truth_fields(cls)


def test_the_truth_is_for_the_worker_alone() -> None:
    acl = access_control(["r0", "r1"], RUN)
    for rid in ("r0", "r1"):
        assert not allowed(acl, rid, "query", "ingress", keys.sim_answer_key(RUN))
        assert not allowed(acl, rid, "declare_subscriber", "ingress", keys.results(RUN))
        assert not allowed(acl, rid, "put", "egress", keys.results(RUN))
    assert allowed(acl, "worker", "query", "ingress", keys.sim_answer_key(RUN))
    assert allowed(acl, "worker", "reply", "egress", keys.sim_answer_key(RUN))
    assert allowed(acl, "sim", "declare_queryable", "ingress", keys.sim_answer_key(RUN))
    assert zenoh.KeyExpr(keys.sim_answer_key(RUN)).intersects(zenoh.KeyExpr(f"{keys.run_prefix(RUN)}/sim/**"))


def test_a_served_episode_spec_holds_the_wording_and_no_truth() -> None:
    cfg = load_config(None, ["robots.count=2"])
    world = load_world(cfg)
    spec = episode_spec(cfg, world, 300.0)
    data = to_json(EpisodeSpec.from_bytes(spec.to_bytes()))
    assert not json_keys(data) & TRUTH_FIELDS
    for question, (grounded, _letter) in zip(spec.questions, world.questions, strict=True):
        assert type(question) is not GroundedQuestion and grounded.evidence_ids
        assert question.text == grounded.text and question.choices == grounded.choices
    key = answer_key(cfg, world)
    assert isinstance(AnswerKey.from_bytes(key.to_bytes()), AnswerKey)
    assert {r.room for r in key.rooms} == set(spec.rooms)
