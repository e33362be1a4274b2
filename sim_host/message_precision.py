"""How precise the robots' messages were, from the sim's record and the answer key.

A kept object (one a message names, relevant or possible target) is *precise* when it stands
in a room that holds the evidence of the question the message answers (the rooms of the
question's ``evidence_ids``). Only the sim host can tell: it knows every object's room and
every question's evidence; the agents never see either. Each (sender, object, question) is
counted once, as a robot sends an object for a request once (``agent.new_objects_only``).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

from commcp_runtime.errors import SchemaError
from commcp_runtime.schema import CalibratedMessage, GroundedQuestion
from commcp_runtime.schema.publications import Published, decode_any
from sim_host.faults import PublicationRecord
from sim_host.loading import World


@dataclass(frozen=True)
class MessagePrecision:
    objects: int = 0  # kept objects, over every message of the episode
    in_evidence_room: int = 0  # ... standing in a room that holds the question's evidence


def evidence_rooms(questions: Iterable[GroundedQuestion], room_of: dict[int, str]) -> dict[str, frozenset[str]]:
    """Per question, the rooms its evidence objects stand in."""
    return {q.qid: frozenset(room_of[i] for i in q.evidence_ids if i in room_of) for q in questions}


def recorded_messages(entries: Iterable[Published]) -> list[CalibratedMessage]:
    """The calibrated messages among a robot's recorded publications."""
    out = []
    for _seq, payload, _to in entries:
        try:
            msg = decode_any(payload)
        except SchemaError:
            continue
        if isinstance(msg, CalibratedMessage):
            out.append(msg)
    return out


def message_precision(
    messages: Iterable[CalibratedMessage], room_of: dict[int, str], evidence: dict[str, frozenset[str]]
) -> MessagePrecision:
    """Kept objects of ``messages``, and those in a room holding their question's evidence."""
    seen: set[tuple[str, int, str]] = set()
    precise = 0
    for msg in messages:
        rooms = evidence.get(msg.qid, frozenset())
        for obj in (*msg.relevant, *msg.possible_targets):
            key = (msg.sender, obj.instance_id, msg.qid)
            if key in seen:
                continue
            seen.add(key)
            precise += room_of.get(obj.instance_id) in rooms
    return MessagePrecision(len(seen), precise)


def record_precision(world: World, record: PublicationRecord) -> MessagePrecision:
    """The precision of every robot's messages in the sim's record."""
    room_of = {o.instance_id: o.room for o in world.scene.objects}
    messages = [msg for rid in world.starts for msg in recorded_messages(record.entries(rid))]
    return message_precision(messages, room_of, evidence_rooms([q for q, _ in world.questions], room_of))
