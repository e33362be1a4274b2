"""A robot's publications as raw payloads: decoding any of them, and packing many into one.

Partners recover missed publications from a robot's ``history`` queryable and a restarted
agent gets its own back from the sim (``Rejoin.publications``); both carry a list of
payloads as ``u32 length | payload`` records (:func:`pack_history` / :func:`unpack_history`).
"""

from __future__ import annotations

import json
import struct

from commcp_runtime.errors import SchemaError
from commcp_runtime.schema import BY_SCHEMA
from commcp_runtime.schema.codec import Message


def pack_history(payloads: list[bytes]) -> bytes:
    return b"".join(struct.pack("<I", len(p)) + p for p in payloads)


def parse_span(payload: bytes) -> tuple[int, int]:
    """A history query's ``first,last`` seqs (both ``history`` queryables take it)."""
    try:
        first, last = (int(v) for v in payload.decode().split(","))
    except ValueError:
        raise SchemaError(f"history query wants 'first,last' seqs, got {payload[:40]!r}") from None
    return first, last


def unpack_history(blob: bytes) -> list[bytes]:
    out, i = [], 0
    while i + 4 <= len(blob):
        (n,) = struct.unpack_from("<I", blob, i)
        out.append(blob[i + 4 : i + 4 + n])
        i += 4 + n
    return out


def decode_any(payload: bytes) -> Message:
    """Decode a payload whose schema is named in its header."""
    if len(payload) < 8:
        raise SchemaError("payload: too short")
    (length,) = struct.unpack_from("<I", payload, 4)
    try:
        name = json.loads(payload[8 : 8 + length]).get("schema")
    except (ValueError, AttributeError) as exc:
        raise SchemaError(f"header: {exc}") from None
    cls = BY_SCHEMA.get(name) if isinstance(name, str) else None
    if cls is None:
        raise SchemaError(f"schema: unknown {name!r}")
    return cls.from_bytes(payload)
