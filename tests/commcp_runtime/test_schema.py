from __future__ import annotations

import dataclasses
import json
import struct
from typing import Any, TypedDict, TypeVar, cast

import numpy as np
import pytest

from commcp_runtime.errors import SchemaError
from commcp_runtime.schema import (
    BY_SCHEMA,
    MESSAGE_TYPES,
    Action,
    AnswerKey,
    AnswerRecord,
    CalibratedMessage,
    CameraSpec,
    ChatMessage,
    ChoiceBatch,
    ChoiceBatchReply,
    ChoiceOutcome,
    ChoicePrompt,
    ChoiceQuery,
    ChoiceReply,
    EpisodeResult,
    EpisodeSpec,
    ErrorReply,
    GenerateBatch,
    GenerateBatchReply,
    GenerateOutcome,
    GeneratePrompt,
    GenerateQuery,
    GenerateReply,
    History,
    HistoryQuery,
    Message,
    ObjectInfo,
    Observation,
    PastView,
    PublicationMeta,
    QuestionResult,
    QuestionSpec,
    Rejoin,
    RejoinQuery,
    Request,
    RobotEvent,
    RobotResult,
    RobotSpec,
    RoomObjects,
    SeenObject,
    SenderMark,
    SharedAnswer,
    Status,
    TimeModel,
    ViewQuery,
)

M = TypeVar("M", bound=Message)


class Env(TypedDict):
    """The envelope fields every sample shares."""

    run: str
    sender: str
    seq: int
    sim_time: float


class ActionBase(TypedDict):
    kind: str
    goal: tuple[float, float]
    goal_yaw: float
    answers: tuple[AnswerRecord, ...]
    comm_seq: int


ENV: Env = {"run": "run0", "sender": "r0", "seq": 3, "sim_time": 12.5}


def obj(i: int = 1) -> ObjectInfo:
    return ObjectInfo(
        instance_id=i, category="pillow", colour="red", position=(1.0, 2.0, 0.5), room="bedroom 1", state="", pixels=120
    )


def question() -> QuestionSpec:
    return QuestionSpec(
        qid="q0",
        owner="r0",
        qtype="identification",
        text="What colour is the pillow?",
        choices=("red", "blue", "green", "white"),
        target_categories=("pillow",),
        attribute="colour",
        room="",
    )


def samples() -> dict[type[Message], Message]:
    rgb = np.random.default_rng(0).integers(0, 255, (24, 32, 3), dtype=np.uint8)
    depth = np.linspace(0, 5, 24 * 32, dtype=np.float32).reshape(24, 32)
    inst = np.arange(24 * 32, dtype=np.int32).reshape(24, 32)
    seen = SeenObject(category="bed", colour="white", position=(3.2, 1.5), probability=0.9, instance_id=4)
    out: list[Message] = [
        EpisodeSpec(
            **ENV,
            scene_id="s1",
            area_m2=120.0,
            bounds=(0, 0, 10, 12),
            rooms=("bedroom 1",),
            robots=(RobotSpec(rid="r0", start=(1, 1, 0)),),
            questions=(question(),),
            time=TimeModel(mode="sim", speed=1, message_rate=1, t_max=800, step_length=3),
            camera=CameraSpec(width=32, height=24, hfov_deg=120, height_m=1.5, tilt_deg=-30, max_depth_m=10),
            seed=7,
        ),
        Action(
            **ENV,
            kind="move",
            goal=(1.0, 2.0),
            goal_yaw=0.5,
            answers=(AnswerRecord(qid="q0", letter="B", answered_by="r1", confidence=0.8),),
            message_seqs=(1, 2),
            comm_seq=2,
            answer_seqs=(2,),
        ),
        Observation(
            **ENV,
            robot="r0",
            step=4,
            pose=(1, 2, 0.1),
            rgb=rgb,
            depth=depth,
            instance=inst,
            visible=(obj(),),
            marks=(SenderMark(sender="r1", seq=5),),
            path_length=3.0,
            reason="",
        ),
        Request(**ENV, qid="q0", question="Where is the pillow?", target_categories=("pillow",)),
        CalibratedMessage(
            **ENV,
            recipient="r1",
            qid="q3",
            target="pillow",
            relevant=(seen,),
            possible_targets=(),
            position=(3.2, 1.5),
            text="I see bed",
            filter="conformal",
        ),
        SharedAnswer(
            **ENV,
            owner="r1",
            qid="q3",
            letter="A",
            confidence=0.9,
            probabilities=(0.9, 0.05, 0.03, 0.02),
            relevance=0.95,
        ),
        Status(**ENV, step=2, answered=("q0",), open=("q1",), note="exploring"),
        ChoiceQuery(
            **ENV,
            model="smollm2",
            messages=(ChatMessage(role="user", content="Hi's 'x'"),),
            options=("A", "B"),
            image=rgb,
            context={"kind": "answer", "n": [1, 2]},
            seed=5,
        ),
        ChoiceReply(
            **ENV,
            model="smollm2",
            backend="oracle",
            oracle=True,
            options=("A", "B"),
            probabilities=(0.25, 0.75),
            error="",
            queue_s=0.001,
            compute_s=0.02,
            batch_size=4,
            replica="w0",
        ),
        ChoiceBatch(
            **ENV,
            model="smollm2",
            image=rgb,
            prompts=(
                ChoicePrompt(
                    messages=(ChatMessage(role="user", content="Is it on?"),),
                    options=("Yes", "No"),
                    context={"kind": "answer", "visible": [{"id": 1}]},
                    seed=2,
                    with_image=True,
                ),
                ChoicePrompt(messages=(ChatMessage(role="user", content="Which?"),), options=("A", "B", "C"), seed=3),
            ),
        ),
        ChoiceBatchReply(
            **ENV,
            model="smollm2",
            backend="oracle",
            oracle=True,
            outcomes=(
                ChoiceOutcome(probabilities=(0.9, 0.1), error=""),
                ChoiceOutcome(probabilities=(), error="option 'C' is not one token"),
            ),
            error="",
            queue_s=0.001,
            compute_s=0.02,
            batch_size=2,
            replica="w0",
        ),
        GenerateQuery(
            **ENV,
            model="smollm2",
            messages=(ChatMessage(role="system", content="s"),),
            max_new_tokens=32,
            temperature=0.7,
            seed=3,
        ),
        GenerateReply(
            **ENV,
            model="smollm2",
            backend="transformers",
            text="ok",
            error="",
            queue_s=0,
            compute_s=0.1,
            batch_size=1,
            replica="w0",
        ),
        GenerateBatch(
            **ENV,
            model="smollm2",
            image=rgb,
            prompts=(
                GeneratePrompt(
                    messages=(ChatMessage(role="user", content="Describe it."),),
                    max_new_tokens=16,
                    temperature=0.7,
                    context={"kind": "object_relevance"},
                    seed=4,
                    with_image=True,
                ),
                GeneratePrompt(messages=(ChatMessage(role="user", content="Why?"),), max_new_tokens=8, temperature=0.0),
            ),
        ),
        GenerateBatchReply(
            **ENV,
            model="smollm2",
            backend="oracle",
            oracle=True,
            outcomes=(GenerateOutcome(text="a bed", error=""), GenerateOutcome(text="", error="bad image")),
            error="",
            queue_s=0.001,
            compute_s=0.02,
            batch_size=2,
            replica="w0",
        ),
        AnswerKey(**ENV, scene_id="s1", rooms=(RoomObjects(room="kitchen", objects=(1, 2)),)),
        EpisodeResult(
            **ENV,
            scene_id="s1",
            area_m2=120.0,
            method="commcp",
            seed=1,
            t_max=800,
            questions=(
                QuestionResult(
                    qid="q0",
                    owner="r0",
                    qtype="state",
                    correct_letter="A",
                    letter="A",
                    answered_by="r1",
                    correct=True,
                    time_answered=12.0,
                ),
            ),
            robots=(
                RobotResult(
                    rid="r0",
                    path_length=10,
                    messages_sent=2,
                    steps=5,
                    finish_time=30,
                    rejoins=1,
                    events=(
                        RobotEvent(kind="vanished", sim_time=12.0, reason="gone"),
                        RobotEvent(kind="rejoined", sim_time=12.0, reason="back"),
                    ),
                ),
            ),
            success_rate=1.0,
            completion_time=30.0,
            ntc=0.04,
            wall_time_s=3.0,
            backend="oracle",
            note="",
        ),
        Rejoin(
            **ENV,
            robot="r0",
            state="rejoin",
            next_seq=4,
            comm_seq=9,
            pose=(1.0, 2.0, 0.5),
            answers=(AnswerRecord(qid="q0", letter="B", answered_by="r1", confidence=0.8),),
            views=(
                PastView(step=0, sim_time=0.0, pose=(1.0, 1.0, 0.0)),
                PastView(step=1, sim_time=3.5, pose=(1.0, 2.0, 0.5)),
            ),
            publications=np.frombuffer(b"abcde", dtype=np.uint8),
            publication_sizes=np.array([3, 0, 2], dtype=np.uint32),
            reason="takes over",
        ),
        HistoryQuery(first=2, last=9),
        History.of([b"abc", b"", b"de"], [4, 2**40]),
        ViewQuery(index=3),
        RejoinQuery(instance="0f3a9c"),
        PublicationMeta(prev=4, sent_to=("r1", "r2"), sent_seqs=(5, 7)),
        ErrorReply(kind="SchemaError", message="field x: bad"),
    ]
    return {type(m): m for m in out}


def sample(cls: type[M]) -> M:
    """The sample of ``cls`` (``samples`` keys each message by its own type)."""
    return cast(M, samples()[cls])


def assert_same(a: Any, b: Any) -> None:
    assert type(a) is type(b)
    for f in dataclasses.fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray):
            assert x.dtype == y.dtype and x.shape == y.shape and np.array_equal(x, y)
        else:
            assert x == y, f.name


def test_every_message_type_has_a_sample_and_a_versioned_schema() -> None:
    assert set(samples()) == set(MESSAGE_TYPES)
    for cls in MESSAGE_TYPES:
        name, _, version = cls.SCHEMA.partition("/")
        assert name.startswith("commcp.") and version.isdigit()
    assert len(BY_SCHEMA) == len(MESSAGE_TYPES)


@pytest.mark.parametrize("cls", MESSAGE_TYPES, ids=lambda c: c.__name__)
def test_round_trip(cls: type[Message]) -> None:
    msg = samples()[cls]
    assert_same(cls.from_bytes(msg.to_bytes()), msg)


def test_observation_arrays_travel_raw_not_as_json() -> None:
    msg = sample(Observation)
    payload = msg.to_bytes()
    assert len(payload) > msg.rgb.nbytes + msg.depth.nbytes + msg.instance.nbytes
    assert b"[[" not in payload[:2000]


def test_wrong_schema_name_is_rejected() -> None:
    payload = sample(Request).to_bytes()
    with pytest.raises(SchemaError, match="schema"):
        Status.from_bytes(payload)


@pytest.mark.parametrize(
    ("build", "field"),
    [
        (lambda: dataclasses.replace(sample(Request), seq=-1), "seq"),
        (lambda: dataclasses.replace(sample(Request), run="bad/run"), "run"),
        (lambda: dataclasses.replace(sample(Request), sim_time=float("nan")), "sim_time"),
        (lambda: dataclasses.replace(sample(Request), question="x" * 600), "question"),
        (lambda: dataclasses.replace(sample(SharedAnswer), letter="E"), "letter"),
        (lambda: dataclasses.replace(sample(SharedAnswer), confidence=1.5), "confidence"),
        (lambda: dataclasses.replace(sample(Action), seq=True), "seq"),
        (lambda: dataclasses.replace(sample(Observation), depth=np.zeros((24, 32), np.float64)), "depth"),
        (lambda: dataclasses.replace(sample(Observation), rgb=np.zeros((24, 31, 3), np.uint8)), "rgb"),
        (lambda: dataclasses.replace(question(), choices=("a", "b", "c")), "choices"),
        (lambda: dataclasses.replace(sample(ChoiceQuery), context={"x": float("inf")}), "context"),
    ],
)
def test_invalid_fields_are_named(build: Any, field: str) -> None:
    with pytest.raises(SchemaError, match=field):
        build()


def test_array_header_must_match_the_bytes() -> None:
    payload = bytearray(sample(Observation).to_bytes())
    with pytest.raises(SchemaError):
        Observation.from_bytes(bytes(payload[:-10]))
    with pytest.raises(SchemaError, match="trailing"):
        Observation.from_bytes(bytes(payload) + b"xx")


def test_unknown_fields_are_rejected() -> None:
    payload = sample(Status).to_bytes().replace(b'"note"', b'"nose"')
    with pytest.raises(SchemaError, match="nose"):
        Status.from_bytes(payload)


@pytest.mark.parametrize("cls", [ChoiceBatch, GenerateBatch])
def test_a_batch_needs_its_image_when_a_prompt_asks_for_it(cls: type[ChoiceBatch | GenerateBatch]) -> None:
    assert isinstance(sample(cls), cls)
    batch: Any = sample(cls)
    with pytest.raises(SchemaError, match="image"):
        dataclasses.replace(batch, image=None)
    plain = tuple(dataclasses.replace(p, with_image=False) for p in batch.prompts)
    assert dataclasses.replace(batch, image=None, prompts=plain).image is None


def test_choice_batch_bad_prompt_is_named() -> None:
    payload = sample(ChoiceBatch).to_bytes()
    (length,) = struct.unpack_from("<I", payload, 4)
    header = json.loads(payload[8 : 8 + length])
    header["fields"]["prompts"][1]["options"] = ["A"]
    raw = json.dumps(header).encode()
    bad = payload[:4] + struct.pack("<I", len(raw)) + raw + payload[8 + length :]
    with pytest.raises(SchemaError, match=r"prompts\[1\]\.options"):
        ChoiceBatch.from_bytes(bad)


def test_a_robot_result_written_before_rejoins_existed_still_decodes() -> None:
    """New fields with defaults keep a message's version: older payloads still decode."""
    payload = sample(EpisodeResult).to_bytes()
    (n,) = struct.unpack_from("<I", payload, 4)
    header = json.loads(payload[8 : 8 + n])
    for robot in header["fields"]["robots"]:
        del robot["rejoins"], robot["events"]
    raw = json.dumps(header).encode()
    old = EpisodeResult.from_bytes(payload[:4] + struct.pack("<I", len(raw)) + raw + payload[8 + n :])
    assert old.robots[0].rejoins == 0 and old.robots[0].events == ()


def test_an_action_names_as_shared_answers_only_seqs_it_reports() -> None:
    base: ActionBase = {"kind": "observe", "goal": (0.0, 0.0), "goal_yaw": 0.0, "answers": (), "comm_seq": 3}
    ok = Action(**ENV, **base, message_seqs=(2, 3), answer_seqs=(3,))
    assert Action.from_bytes(ok.to_bytes()).answer_seqs == (3,)
    with pytest.raises(SchemaError, match="answer_seqs"):
        Action(**ENV, **base, message_seqs=(2,), answer_seqs=(3,))
