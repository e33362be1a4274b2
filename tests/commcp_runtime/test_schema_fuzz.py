"""Mutated, truncated and random payloads only ever raise SchemaError."""

from __future__ import annotations

import contextlib

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from commcp_runtime.errors import SchemaError
from commcp_runtime.schema import MESSAGE_TYPES, Message

from .test_schema import samples

PAYLOADS = {cls: samples()[cls].to_bytes() for cls in MESSAGE_TYPES}


def decode_or_schema_error(cls: type[Message], payload: bytes) -> None:
    with contextlib.suppress(SchemaError):
        cls.from_bytes(payload)


@settings(max_examples=1500, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from(MESSAGE_TYPES), st.binary(max_size=512))
def test_random_bytes(cls: type[Message], data: bytes) -> None:
    decode_or_schema_error(cls, data)


@settings(max_examples=1500, deadline=None)
@given(st.sampled_from(MESSAGE_TYPES), st.data())
def test_truncated_payloads(cls: type[Message], data: st.DataObject) -> None:
    payload = PAYLOADS[cls]
    cut = data.draw(st.integers(0, len(payload) - 1))
    with pytest.raises(SchemaError):
        cls.from_bytes(payload[:cut])


@pytest.mark.parametrize("cls", MESSAGE_TYPES, ids=lambda c: c.__name__)
def test_mutated_payloads(cls: type[Message]) -> None:
    """Seeded byte flips, insertions and JSON-token swaps in the header region."""
    rng = np.random.default_rng(1234)
    base = PAYLOADS[cls]
    header_end = min(len(base), 8 + int.from_bytes(base[4:8], "little"))
    tokens = [b"0", b"-1", b"1e400", b"null", b"true", b'""', b"[]", b"{}", b'"x"', b"9" * 30]
    for _ in range(400):
        payload = bytearray(base)
        pos = int(rng.integers(0, header_end))
        choice = rng.integers(0, 3)
        if choice == 0:
            payload[pos] = int(rng.integers(0, 256))
        elif choice == 1:
            payload[pos:pos] = tokens[int(rng.integers(0, len(tokens)))]
        else:
            del payload[pos : pos + int(rng.integers(1, 8))]
        decode_or_schema_error(cls, bytes(payload))


JSON = st.recursive(
    st.none() | st.booleans() | st.integers(-(2**70), 2**70) | st.floats(allow_nan=False) | st.text(max_size=20),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4),
    max_leaves=12,
)


def _reencode(header: dict[str, object], body: bytes) -> bytes:
    import json
    import struct

    raw = json.dumps(header).encode()
    return struct.pack("<4sI", b"CCP1", len(raw)) + raw + body


@settings(max_examples=2000, deadline=None)
@given(st.sampled_from(MESSAGE_TYPES), st.data(), JSON)
def test_well_formed_headers_with_wrong_values(cls: type[Message], data: st.DataObject, value: object) -> None:
    """Valid JSON, correct lengths, one field (or array spec entry) replaced by anything."""
    import json

    payload = PAYLOADS[cls]
    length = int.from_bytes(payload[4:8], "little")
    header = json.loads(payload[8 : 8 + length])
    body = payload[8 + length :]
    fields = header["fields"]
    target = data.draw(st.sampled_from(["fields", "arrays", "schema"] if header["arrays"] else ["fields", "schema"]))
    if target == "fields" and fields:
        fields[data.draw(st.sampled_from(sorted(fields)))] = value
    elif target == "arrays":
        spec = header["arrays"][0]
        spec[data.draw(st.sampled_from(sorted(spec)))] = value
    else:
        header["schema"] = value
    decode_or_schema_error(cls, _reencode(header, body))
