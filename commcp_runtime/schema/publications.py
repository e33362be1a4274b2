"""A robot's publications as raw payloads: decoding any of them, and packing many into one.

Partners recover missed publications from a robot's ``history`` queryable, asked with a
:class:`~commcp_runtime.schema.transport.HistoryQuery`; the reply is a
:class:`~commcp_runtime.schema.transport.History` (:func:`pack_history` /
:func:`unpack_history`). It holds only what was published for the robot that asked (its
key ends in the asker, :func:`commcp_runtime.keys.robot_history`): each publication
addressed to another robot is left out and its seq named instead (:func:`history_for`,
:func:`unpack_history_skips`). A restarted agent gets its own back from the sim in
``Rejoin.publications`` (:meth:`~commcp_runtime.schema.messages.Rejoin.own_publications`).
"""

from __future__ import annotations

import json
import re
import struct
from collections.abc import Iterable

from commcp_runtime.errors import SchemaError
from commcp_runtime.keys import RECORD_ASKER
from commcp_runtime.schema import BY_SCHEMA, CalibratedMessage, Envelope, SharedAnswer
from commcp_runtime.schema.codec import Message
from commcp_runtime.schema.transport import History


def pack_history(payloads: list[bytes], skipped: Iterable[int] = ()) -> bytes:
    """A history reply: ``payloads``, and the ``skipped`` seqs (not for the asker)."""
    return History.of(payloads, skipped).to_bytes()


def addressee(msg: object) -> str | None:
    """The one robot a publication is for (a message's recipient, an answer's question owner); None: for all."""
    if isinstance(msg, CalibratedMessage):
        return msg.recipient
    if isinstance(msg, SharedAnswer):
        return msg.owner
    return None


Published = tuple[int, bytes, str | None]  # seq, payload, addressee (None: for every robot)


def history_entry(payload: bytes, msg: Envelope) -> Published:
    """The entry a history keeps of one publication (``msg`` is ``payload`` decoded): its
    addressee taken once, so that serving the history never decodes it again."""
    return msg.seq, payload, addressee(msg)


def history_for(asker: str, entries: Iterable[Published]) -> bytes:
    """A history reply for ``asker`` from ``(seq, payload, addressee)`` entries: what was
    published for every robot or for ``asker``, and the seqs of the rest named (all of it
    for the sim's record, :data:`~commcp_runtime.keys.RECORD_ASKER`)."""
    if asker == RECORD_ASKER:
        return pack_history([payload for _, payload, _ in entries])
    kept: list[bytes] = []
    skipped: list[int] = []
    for seq, payload, to in entries:
        if to is None or to == asker:
            kept.append(payload)
        else:
            skipped.append(seq)
    return pack_history(kept, skipped)


def unpack_history(blob: bytes) -> list[bytes]:
    """The payloads of a history reply (any seqs it names as left out are ignored)."""
    return unpack_history_skips(blob)[0]


def unpack_history_skips(blob: bytes) -> tuple[list[bytes], list[int]]:
    """The payloads of a history reply and the seqs it names as left out (not for the
    asker); SchemaError when ``blob`` is no :class:`History`."""
    history = History.from_bytes(blob)
    return history.publications(), history.skipped_seqs()


# How the codec starts every envelope's header (fields in their order: run, sender, seq).
_ENVELOPE_HEAD = re.compile(
    rb'CCP1.{4}\{"schema":"[A-Za-z0-9_./-]{1,128}","fields":\{"run":"([A-Za-z0-9][A-Za-z0-9_.-]{0,63})",'
    rb'"sender":"([A-Za-z0-9][A-Za-z0-9_.-]{0,63})","seq":(0|[1-9][0-9]{0,15})[,}]',
    re.DOTALL,
)
HEAD_BYTES = 512  # the header's start that :func:`peek` reads


def peek(payload: bytes) -> tuple[str, str, int] | None:
    """The run, sender and seq at the start of a publication's header, read without decoding
    it: a few microseconds whatever its size (decoding a 41 kB message takes milliseconds).
    None when the header does not start as the codec writes one. Only for dropping a
    publication early, for its seq: what a publication holds is what :func:`decode_any` says."""
    head = _ENVELOPE_HEAD.match(payload, 0, HEAD_BYTES)
    if head is None:
        return None
    return head[1].decode(), head[2].decode(), int(head[3])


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
