"""The compiled field checks: what they accept and normalise, and the SchemaError naming the
field (path and reason) when they do not, on construction and on decoding."""

from __future__ import annotations

import dataclasses
import json
import re
import struct
from typing import TYPE_CHECKING, Any, cast

import numpy as np
import pytest

from commcp_runtime.errors import SchemaError
from commcp_runtime.schema import EpisodeSpec, Message, Observation, SenderMark
from commcp_runtime.schema.codec import _checks, to_json
from commcp_runtime.schema.compiled import Invalid
from commcp_runtime.schema.messages import ChoiceQuery, GroundedQuestion
from commcp_runtime.schema.wire import split

from .test_schema import question, samples

if TYPE_CHECKING:
    from _typeshed import DataclassInstance


def _sample(cls: type[Message]) -> DataclassInstance:
    # every sample is a dataclass instance, though their base ``Message`` is not declared one
    return cast("DataclassInstance", samples()[cls])


def _exactly(message: str) -> str:
    return f"^{re.escape(message)}$"


def test_every_sample_field_passes_its_own_check_unchanged() -> None:
    checked = 0
    for sample in samples().values():
        for name, check in _checks(type(sample)):
            value = getattr(sample, name)
            out = check(value)
            assert out is value or (type(out) is type(value) and out == value), f"{type(sample).__name__}.{name}"
            checked += 1
    assert checked > 200


def test_values_are_normalised() -> None:
    changed = dataclasses.replace(_sample(Observation), pose=[1, 2, 0], marks=[SenderMark(sender="r1", seq=5)])
    obs = cast(Observation, changed)
    assert obs.pose == (1.0, 2.0, 0.0) and all(type(x) is float for x in obs.pose)
    assert type(obs.marks) is tuple and obs.marks[0].seq == 5


BAD_FIELDS: list[tuple[type[Message], str, Any, str]] = [
    (Observation, "seq", -1, "seq: must be >= 0, got -1"),
    (Observation, "step", 2**32, f"step: must be <= {2**31}, got {2**32}"),
    (Observation, "sim_time", float("nan"), "sim_time: must be finite, got nan"),
    (Observation, "sender", 7, "sender: expected str, got int"),
    (Observation, "step", 1.0, "step: expected int, got float"),
    (Observation, "step", True, "step: expected int, got bool"),
    (Observation, "blocked", 1, "blocked: expected bool, got int"),
    (Observation, "run", "", "run: not a valid id (letters, digits, '_', '-', '.'; max 64): ''"),
    (Observation, "reason", "x" * 130, "reason: longer than 128 characters (130)"),
    (Observation, "rgb", np.zeros((2, 2, 3), np.float32), "rgb: dtype must be uint8, got float32"),
    (Observation, "depth", np.zeros(3, np.float32), "depth: must have 2 dimensions, got shape (3,)"),
    (Observation, "rgb", [1], "rgb: expected numpy array, got list"),
    (Observation, "pose", (1.0, 2.0), "pose: expected 3 items, got 2"),
    (Observation, "pose", (1.0, "a", 0.0), "pose[1]: expected float, got str"),
    (Observation, "pose", 3.0, "pose: expected a sequence, got float"),
    (Observation, "marks", (SenderMark(sender="r1", seq=1), 5), "marks[1]: expected SenderMark, got int"),
    (EpisodeSpec, "robots", (), "robots: must hold 1..256 items, got 0"),
    (ChoiceQuery, "context", [], "context: expected a JSON object, got list"),
    (ChoiceQuery, "context", {"a": float("nan")}, "context: not JSON-serialisable (Out of range float values are "),
]


@pytest.mark.parametrize(("cls", "field", "value", "message"), BAD_FIELDS, ids=lambda x: str(x)[:24])
def test_a_bad_value_gets_the_field_and_reason(cls: type[Message], field: str, value: Any, message: str) -> None:
    with pytest.raises(SchemaError, match=f"^{re.escape(message)}"):
        dataclasses.replace(_sample(cls), **{field: value})


def test_the_choices_are_listed() -> None:
    spec = _sample(EpisodeSpec)
    with pytest.raises(SchemaError, match=_exactly("mode: must be one of sim, realtime; got 'x'")):
        dataclasses.replace(cast("DataclassInstance", cast(EpisodeSpec, spec).time), mode="x")


def _decode_with(cls: type[Message], change: Any) -> Message:
    """Decode the sample of ``cls`` after ``change`` edited its header's fields."""
    header, body, _ = split(samples()[cls].to_bytes())
    change(header["fields"])
    raw = json.dumps(header).encode()
    return cls.from_bytes(struct.pack("<4sI", b"CCP1", len(raw)) + raw + body)


def _set_start_y(fields: dict[str, Any]) -> None:
    fields["robots"][0]["start"][1] = "x"


def _drop_qid(fields: dict[str, Any]) -> None:
    del fields["questions"][0]["qid"]


def _unknown_in_robot(fields: dict[str, Any]) -> None:
    fields["robots"][0].update(zz=1, aa=2)


def _unknown_at_top(fields: dict[str, Any]) -> None:
    fields["zz"] = 1


def _duplicate_choice(fields: dict[str, Any]) -> None:
    fields["questions"][0]["choices"][1] = "RED"


def _robot_not_an_object(fields: dict[str, Any]) -> None:
    fields["robots"][0] = 3


DECODED = [
    (_set_start_y, "robots[0].start[1]: expected float, got str"),
    (_drop_qid, "questions[0].qid: missing"),
    (_unknown_in_robot, "robots[0]: unknown field(s) aa, zz"),
    (_unknown_at_top, "EpisodeSpec: unknown field(s) zz"),
    (_duplicate_choice, "questions[0].choices: duplicates"),
    (_robot_not_an_object, "robots[0]: expected an object for RobotSpec, got int"),
]


@pytest.mark.parametrize(("change", "message"), DECODED, ids=[m for _, m in DECODED])
def test_a_decoded_payload_names_the_nested_field(change: Any, message: str) -> None:
    with pytest.raises(SchemaError, match=_exactly(message)):
        _decode_with(EpisodeSpec, change)


def test_a_record_read_at_a_path_names_it() -> None:
    data = {**to_json(question()), "evidence_ids": [3, 0]}
    with pytest.raises(SchemaError, match=_exactly("file.json[3].evidence_ids[1]: must be >= 1, got 0")):
        GroundedQuestion._from_fields(data, "file.json[3]")
    with pytest.raises(SchemaError, match=_exactly("file.json[3]: unknown field(s) zz")):
        GroundedQuestion._from_fields({**data, "zz": 1}, "file.json[3]")
    with pytest.raises(SchemaError, match=_exactly("file.json[3].owner: missing")):
        GroundedQuestion._from_fields({"qid": 5}, "file.json[3]")  # read before any field is checked
    with pytest.raises(SchemaError, match=_exactly("choices: duplicates")):
        GroundedQuestion._from_fields({**data, "choices": ["a", "A"], "evidence_ids": []})
    assert GroundedQuestion._from_fields({**data, "evidence_ids": [3]}).evidence_ids == (3,)


def test_a_failure_gathers_its_path_level_by_level() -> None:
    leaf = Invalid("must be >= 0, got -1").within("[2]").within("seq")
    assert leaf.path == "seq[2]"
    nested = Invalid("must be >= 0, got -1", "seq").within("[2]").within("marks").within("observation")
    assert nested.message("X") == "observation.marks[2].seq: must be >= 0, got -1"
    assert Invalid("unknown field(s) zz").message("Rec") == "Rec: unknown field(s) zz"
    own = Invalid("choices: duplicates", whole=True)
    assert own.message("Rec") == "choices: duplicates"
    assert own.within("[1]").within("questions").message("Rec") == "questions[1].choices: duplicates"
