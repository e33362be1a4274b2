"""The runtime's own payloads (schema/transport.py): round trips, a wrong name or version
refused, and the bounds the hand-made formats they replace enforced."""

from __future__ import annotations

import dataclasses
import json
import struct
from typing import Any

import numpy as np
import pytest

from commcp_runtime.bus.pubsub import MAX_META
from commcp_runtime.errors import SchemaError
from commcp_runtime.schema import (
    History,
    HistoryQuery,
    Message,
    PublicationMeta,
    Rejoin,
    RejoinQuery,
    ViewQuery,
)
from commcp_runtime.schema.publications import decode_any, history_for, pack_history, unpack_history_skips

from .test_schema import sample

MAX_SEQ = 2**53
GOOD: dict[type[Message], Message] = {
    HistoryQuery: HistoryQuery(first=0, last=0),
    ViewQuery: ViewQuery(index=0),
    RejoinQuery: RejoinQuery(instance="a"),
    PublicationMeta: PublicationMeta(prev=0),
}


def rewritten(payload: bytes, **changes: Any) -> bytes:
    """``payload`` with its header's ``schema`` or fields changed, re-framed (lengths right)."""
    length = int.from_bytes(payload[4:8], "little")
    header = json.loads(payload[8 : 8 + length])
    if "schema" in changes:
        header["schema"] = changes.pop("schema")
    header["fields"].update(changes)
    raw = json.dumps(header).encode()
    return struct.pack("<4sI", b"CCP1", len(raw)) + raw + payload[8 + length :]


@pytest.mark.parametrize(
    "msg",
    [
        HistoryQuery(first=0, last=-1),
        HistoryQuery(first=3, last=MAX_SEQ),
        ViewQuery(index=0),
        RejoinQuery(instance=""),
        RejoinQuery(instance="ab" * 32),
        PublicationMeta(prev=-1),
        PublicationMeta(prev=4, sent_to=("r0", "r2"), sent_seqs=(5, 9)),
    ],
    ids=repr,
)
def test_round_trip(msg: Message) -> None:
    assert type(msg).from_bytes(msg.to_bytes()) == msg


def test_a_history_round_trips_its_payloads_and_skipped_seqs() -> None:
    payloads = [b"ab", b"", b"\xff\xff\xff\xff", b"c" * 70_000]
    blob = History.of(payloads, [5, MAX_SEQ]).to_bytes()
    got = History.from_bytes(blob)
    assert got.publications() == payloads and got.skipped_seqs() == [5, MAX_SEQ]
    assert unpack_history_skips(pack_history([], [])) == ([], [])
    assert unpack_history_skips(history_for("r1", [(0, b"x", None), (1, b"y", "r2"), (2, b"z", "r1")])) == (
        [b"x", b"z"],
        [1],
    )


@pytest.mark.parametrize(
    "payload",
    [
        ViewQuery(index=1).to_bytes(),  # another message
        rewritten(HistoryQuery(first=1, last=2).to_bytes(), schema="commcp.HistoryQuery/2"),  # another version
        rewritten(HistoryQuery(first=1, last=2).to_bytes(), schema="commcp.HistoryQuery"),  # no version
        b"1,2",  # the old text form
    ],
    ids=["other-name", "other-version", "no-version", "old-format"],
)
def test_a_history_query_of_another_schema_is_refused(payload: bytes) -> None:
    with pytest.raises(SchemaError, match=r"schema: expected commcp\.HistoryQuery/1|payload"):
        HistoryQuery.from_bytes(payload)


def test_the_messages_check_each_others_names() -> None:
    every = [HistoryQuery(first=0, last=0), History.of([b"x"]), ViewQuery(index=0), RejoinQuery(instance="a")]
    every.append(PublicationMeta(prev=0))
    for msg in every:
        assert type(decode_any(msg.to_bytes())) is type(msg)
        for other in every:
            if type(other) is not type(msg):
                with pytest.raises(SchemaError, match=rf"schema: expected {type(other).SCHEMA}, got '{msg.SCHEMA}'"):
                    type(other).from_bytes(msg.to_bytes())


@pytest.mark.parametrize(
    "cls,fields,error",
    [
        (HistoryQuery, {"first": -1, "last": 0}, "first: must be >= 0"),
        (HistoryQuery, {"first": 0, "last": -2}, "last: must be >= -1"),
        (HistoryQuery, {"first": 0, "last": MAX_SEQ + 1}, "last: must be <="),
        (HistoryQuery, {"first": "0", "last": 1}, "first: expected int"),
        (ViewQuery, {"index": -1}, "index: must be >= 0"),
        (ViewQuery, {"index": 2**31 + 1}, "index: must be <="),
        (ViewQuery, {"index": 1.5}, "index: expected int"),
        (RejoinQuery, {"instance": "not hex!"}, "instance: not a hex nonce"),
        (RejoinQuery, {"instance": "a" * 65}, "instance: longer than 64"),
        (PublicationMeta, {"prev": -2}, "prev: must be >= -1"),
        (PublicationMeta, {"prev": 0, "sent_to": ("r1",), "sent_seqs": ()}, "sent_seqs: one per robot"),
        (PublicationMeta, {"prev": 0, "sent_to": ("r1", "r1"), "sent_seqs": (1, 2)}, "sent_to: a robot named twice"),
        (PublicationMeta, {"prev": 0, "sent_to": ("r 1",), "sent_seqs": (1,)}, r"sent_to\[0\]: not a valid id"),
        (PublicationMeta, {"prev": 0, "sent_to": ("r1",), "sent_seqs": (-1,)}, r"sent_seqs\[0\]: must be >= 0"),
        (
            PublicationMeta,
            {"prev": 0, "sent_to": tuple(f"r{i}" for i in range(257)), "sent_seqs": tuple(range(257))},
            "sent_to: must hold 0..256 items",
        ),
    ],
)
def test_bounds(cls: type[Message], fields: dict[str, Any], error: str) -> None:
    with pytest.raises(SchemaError, match=error):
        cls(**fields)
    with pytest.raises(SchemaError, match=error):  # the same on the wire
        cls.from_bytes(rewritten(GOOD[cls].to_bytes(), **fields))


def test_a_history_whose_sizes_do_not_add_up_is_refused() -> None:
    with pytest.raises(SchemaError, match="sizes: the sizes add up to 5 bytes, the payloads hold 4"):
        History(payloads=np.zeros(4, np.uint8), sizes=np.array([2, 3], np.uint32), skipped=np.zeros(0, np.int64))
    blob = History.of([b"abc", b"d"]).to_bytes()  # body: b"abcd", sizes 3 and 1, no skipped seq
    with pytest.raises(SchemaError, match="sizes: the sizes add up to 5 bytes, the payloads hold 4"):
        History.from_bytes(blob[:-4] + struct.pack("<I", 2))
    with pytest.raises(SchemaError):
        History.from_bytes(blob[:-1])  # truncated


@pytest.mark.parametrize("seq", [-1, MAX_SEQ + 1])
def test_a_history_naming_a_seq_out_of_range_is_refused(seq: int) -> None:
    with pytest.raises(SchemaError, match=rf"skipped: every seq must be in 0\.\.{MAX_SEQ}"):
        History.of([b"x"], [3, seq])


def test_a_history_with_another_dtype_is_refused() -> None:
    blob = History.of([b"x"], [1]).to_bytes()
    with pytest.raises(SchemaError, match="sizes: dtype must be <u4"):
        History.from_bytes(blob.replace(b'"dtype":"<u4"', b'"dtype":"<i4"'))


def test_a_rejoin_carries_its_publications_with_their_sizes() -> None:
    rejoin = sample(Rejoin)
    assert rejoin.SCHEMA == "commcp.Rejoin/2"
    assert Rejoin.from_bytes(rejoin.to_bytes()).own_publications() == [b"abc", b"", b"de"]
    payload = rejoin.to_bytes()  # its last bytes: the sizes 3, 0, 2
    with pytest.raises(SchemaError, match="publication_sizes: the sizes add up to 4 bytes, the payloads hold 5"):
        Rejoin.from_bytes(payload[:-4] + struct.pack("<I", 1))
    with pytest.raises(SchemaError, match="publication_sizes: needed with publications"):
        dataclasses.replace(rejoin, publication_sizes=None)
    with pytest.raises(SchemaError, match=r"schema: expected commcp\.Rejoin/2, got 'commcp\.Rejoin/1'"):
        Rejoin.from_bytes(rewritten(rejoin.to_bytes(), schema="commcp.Rejoin/1"))
    bare = dataclasses.replace(rejoin, publications=None, publication_sizes=None)
    assert Rejoin.from_bytes(bare.to_bytes()).own_publications() == []


def test_a_meta_names_each_receivers_previous_publication() -> None:
    meta = PublicationMeta(prev=4, sent_to=("r0", "r2"), sent_seqs=(5, 9))
    assert [meta.prev_for(r) for r in ("r0", "r1", "r2")] == [5, 4, 9]


def test_a_meta_for_a_full_team_fits_the_bus_attachment() -> None:
    """255 partners each sent an addressed publication since the last one for all, at seqs
    past a million: still within what the bus carries after the send stamp."""
    meta = PublicationMeta(
        prev=10**6, sent_to=tuple(f"r{i}" for i in range(255)), sent_seqs=tuple(10**6 + i for i in range(255))
    )
    assert len(meta.to_bytes()) <= MAX_META
