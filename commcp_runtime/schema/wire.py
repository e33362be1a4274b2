"""The wire layout of one payload, and its parsing (everything but the fields' checks).

Wire layout::

    b"CCP1" | u32 little-endian header length | header (UTF-8 JSON) | array bytes

The header is ``{"schema": "<name>/<version>", "fields": {...}, "arrays": [...]}``. Every
top-level ``np.ndarray`` field travels as raw C-ordered bytes, described in ``arrays`` by
name, dtype, shape, offset and byte count; everything else is JSON. A malformed payload
raises :class:`~commcp_runtime.errors.SchemaError` naming the part.
"""

from __future__ import annotations

import json
import struct
from collections.abc import Mapping
from typing import Any

import numpy as np

from commcp_runtime.errors import SchemaError

MAGIC = b"CCP1"
HEADER = struct.Struct("<4sI")
MAX_HEADER_BYTES = 8 * 1024 * 1024


def _fail(path: str, reason: str) -> SchemaError:
    return SchemaError(f"{path}: {reason}")


def frame(header: bytes, blobs: list[bytes]) -> bytes:
    """One payload: the magic, the header's length, the header, the array bytes."""
    return b"".join([HEADER.pack(MAGIC, len(header)), header, *blobs])


def _constant(name: str, seen: list[str]) -> float:
    """json's default for NaN / Infinity / -Infinity, noting that the header held one."""
    seen.append(name)
    return float(name)


def split(payload: bytes) -> tuple[dict[str, Any], bytes, int]:
    """The header, the array bytes, and the header's length (-1 when it held NaN/Infinity)."""
    if len(payload) < HEADER.size:
        raise _fail("payload", f"too short ({len(payload)} bytes)")
    magic, length = HEADER.unpack_from(payload)
    if magic != MAGIC:
        raise _fail("payload", "not a CommCP payload (bad magic)")
    if length > MAX_HEADER_BYTES or HEADER.size + length > len(payload):
        raise _fail("payload", f"header length {length} exceeds payload")
    raw = payload[HEADER.size : HEADER.size + length]
    constants: list[str] = []
    try:
        header = json.loads(raw.decode("utf-8"), parse_constant=lambda c: _constant(c, constants))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise _fail("header", f"invalid JSON ({exc})") from None
    if not isinstance(header, dict):
        raise _fail("header", "must be a JSON object")
    return header, payload[HEADER.size + length :], -1 if constants else length


def fields_of(header: Mapping[str, Any]) -> dict[str, Any]:
    fields = header.get("fields")
    if not isinstance(fields, dict):
        raise _fail("fields", "missing or not an object")
    return dict(fields)


def arrays_of(meta: Mapping[str, Mapping[str, Any]], header: Mapping[str, Any], body: bytes) -> dict[str, np.ndarray]:
    """The arrays the header describes; ``meta``: the metadata of each array field, by name."""
    specs = header.get("arrays")
    if not isinstance(specs, list):
        raise _fail("arrays", "missing or not a list")
    out: dict[str, np.ndarray] = {}
    expected_offset = 0
    for i, spec in enumerate(specs):
        name, arr = _one_array(spec, meta, body, expected_offset, f"arrays[{i}]")
        if name in out:
            raise _fail(f"arrays[{i}]", f"duplicate array {name!r}")
        out[name] = arr
        expected_offset += arr.nbytes
    if expected_offset != len(body):
        raise _fail("arrays", f"{len(body) - expected_offset} trailing bytes after the arrays")
    return out


def _is_dim(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and 0 <= value < 1 << 31


def _one_array(
    spec: Any, meta: Mapping[str, Mapping[str, Any]], body: bytes, offset: int, path: str
) -> tuple[str, np.ndarray]:
    if not isinstance(spec, dict):
        raise _fail(path, "must be an object")
    name = spec.get("name")
    if not isinstance(name, str) or name not in meta:
        raise _fail(path, f"unknown array field {name!r}")
    want = np.dtype(meta[name]["dtype"])
    if spec.get("dtype") != want.str:
        raise _fail(name, f"dtype must be {want.str}, header says {spec.get('dtype')!r}")
    shape = spec.get("shape")
    if not isinstance(shape, list) or not all(_is_dim(s) for s in shape):
        raise _fail(name, f"bad shape {shape!r}")
    nbytes = int(np.prod(shape, dtype=np.int64)) * want.itemsize
    if spec.get("offset") != offset or spec.get("nbytes") != nbytes:
        raise _fail(name, f"offset/nbytes {spec.get('offset')}/{spec.get('nbytes')} do not match shape {shape}")
    if offset + nbytes > len(body):
        raise _fail(name, f"truncated: needs {nbytes} bytes at {offset}, body has {len(body)}")
    if nbytes == 0:
        return name, np.empty(shape, dtype=want)
    arr = np.frombuffer(body, dtype=want, count=nbytes // want.itemsize, offset=offset)
    return name, arr.reshape(shape)
