"""JSON objects (a query's context) nested too deep are refused, built or decoded."""

from __future__ import annotations

import json
import struct
from typing import Any

import pytest

from commcp_runtime.errors import SchemaError
from commcp_runtime.schema import ChatMessage, ChoicePrompt, ChoiceQuery
from commcp_runtime.schema.codec import MAX_JSON_DEPTH, _json_depth


def nested(depth: int) -> dict[str, Any]:
    """An object ``depth`` containers deep (lists and objects in turn), brackets in its strings."""
    value: Any = {"leaf": "[{not a bracket}]"}
    for level in range(depth - 1):
        value = [value, "]]"] if (depth - level) % 2 == 1 else {"x": value, "y": "{{"}
    assert isinstance(value, dict)
    return value


def query(context: dict[str, Any]) -> ChoiceQuery:
    message = ChatMessage(role="user", content="?")
    return ChoiceQuery(run="t", sender="r0", seq=0, sim_time=0.0, model="m", messages=(message,), options=("A", "B"),
                       context=context)  # fmt: skip


def test_building_refuses_a_context_nested_too_deep() -> None:
    assert _json_depth(nested(MAX_JSON_DEPTH)) == MAX_JSON_DEPTH  # the helper builds what it says
    query(nested(MAX_JSON_DEPTH))
    with pytest.raises(SchemaError, match="nested deeper"):
        query(nested(MAX_JSON_DEPTH + 1))
    with pytest.raises(SchemaError, match="nested deeper"):
        ChoicePrompt(messages=(ChatMessage(role="user", content="?"),), options=("A", "B"),
                     context=nested(MAX_JSON_DEPTH + 1))  # fmt: skip


def deeper_on_the_wire(payload: bytes, context: dict[str, Any]) -> bytes:
    """``payload`` with its context replaced by ``context`` (a peer that skips the checks)."""
    (length,) = struct.unpack_from("<I", payload, 4)
    header = json.loads(payload[8 : 8 + length])
    header["fields"]["context"] = context
    raw = json.dumps(header).encode()
    return payload[:4] + struct.pack("<I", len(raw)) + raw + payload[8 + length :]


@pytest.mark.parametrize("extra", [0, 1, 2, 3])
def test_decoding_refuses_a_context_nested_too_deep(extra: int) -> None:
    payload = query({"kind": "x"}).to_bytes()
    ok = ChoiceQuery.from_bytes(deeper_on_the_wire(payload, nested(MAX_JSON_DEPTH)))
    assert _json_depth(ok.context) == MAX_JSON_DEPTH
    with pytest.raises(SchemaError, match="nested deeper"):
        ChoiceQuery.from_bytes(deeper_on_the_wire(payload, nested(MAX_JSON_DEPTH + 1 + extra)))


def test_a_shallow_context_is_not_walked_and_a_bracketed_one_is(monkeypatch: pytest.MonkeyPatch) -> None:
    """Built or decoded, a JSON object with few brackets in its text is known shallow without
    walking it; brackets in its strings make the codec walk it, and it still passes."""
    from commcp_runtime.schema import codec

    walked: list[int] = []
    real = codec._json_depth

    def counted(value: Any) -> int:
        walked.append(1)
        return real(value)

    monkeypatch.setattr(codec, "_json_depth", counted)
    shallow = {"kind": "x", "observed": {"position": [1.0, 2.0]}}
    ChoiceQuery.from_bytes(query(shallow).to_bytes())
    assert walked == []
    bracketed = {"kind": "[" * (MAX_JSON_DEPTH + 1)}
    decoded = ChoiceQuery.from_bytes(query(bracketed).to_bytes())
    assert decoded.context == bracketed
    assert walked == [1, 1]  # built once, decoded once
