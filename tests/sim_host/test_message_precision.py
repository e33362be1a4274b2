"""Message precision from the sim's record and the answer key; the counters in the result."""

from __future__ import annotations

from commcp_runtime.geometry import Pose2D
from commcp_runtime.schema import CalibratedMessage, GroundedQuestion, SeenObject
from commcp_runtime.schema.publications import history_entry
from sim_host.episode import Episode
from sim_host.message_precision import MessagePrecision, evidence_rooms, message_precision, recorded_messages

ROOMS = {1: "kitchen", 2: "kitchen", 3: "bedroom", 4: "bathroom", 9: "kitchen"}


def question(qid: str, owner: str, evidence: tuple[int, ...]) -> GroundedQuestion:
    return GroundedQuestion(
        qid=qid,
        owner=owner,
        qtype="identification",
        text="What colour is the mug?",
        choices=("red", "blue", "green", "white"),
        target_categories=("mug",),
        evidence_ids=evidence,
        attribute="colour",
        room="",
    )


def seen(i: int) -> SeenObject:
    return SeenObject(category="thing", colour="red", position=(0.0, 0.0), probability=0.9, instance_id=i)


def message(sender: str, qid: str, relevant: tuple[int, ...], targets: tuple[int, ...], seq: int) -> CalibratedMessage:
    return CalibratedMessage(
        run="t",
        sender=sender,
        seq=seq,
        sim_time=1.0,
        recipient="r0" if sender == "r1" else "r1",
        qid=qid,
        target="mug",
        relevant=tuple(seen(i) for i in relevant),
        possible_targets=tuple(seen(i) for i in targets),
        position=(0.0, 0.0),
        text="...",
        filter="none",
    )


def test_precision_counts_kept_objects_in_the_evidence_rooms() -> None:
    evidence = evidence_rooms([question("q0", "r0", (9,)), question("q1", "r1", (3, 4))], ROOMS)
    assert evidence == {"q0": frozenset({"kitchen"}), "q1": frozenset({"bedroom", "bathroom"})}
    msgs = [
        message("r1", "q0", (1, 3), (2,), 1),  # 1, 2 in the kitchen (q0's evidence), 3 not
        message("r1", "q0", (1,), (), 2),  # 1 again for q0 from r1: counted once
        message("r0", "q1", (4, 1), (), 1),  # 4 in the bathroom (q1's), 1 not
    ]
    assert message_precision(msgs, ROOMS, evidence) == MessagePrecision(objects=5, in_evidence_room=3)


def test_recorded_messages_reads_the_records_entries() -> None:
    msg = message("r1", "q0", (1,), (), 3)
    entries = [history_entry(msg.to_bytes(), msg), (4, b"not a message", None)]
    assert recorded_messages(entries) == [msg]


def test_the_result_carries_the_message_counters() -> None:
    q = question("q0", "r0", (9,))
    ep = Episode([(q, "A")], {"r0": Pose2D(0.0, 0.0, 0.0), "r1": Pose2D(1.0, 0.0, 0.0)}, 100.0)
    ep.robots["r0"].frontier_with_messages, ep.robots["r0"].frontier_changed = 7, 2
    res = ep.result(
        "t", 1, "scene", 10.0, "no-cp", 0, 1.0, "b", precision=MessagePrecision(objects=5, in_evidence_room=3)
    )
    again = type(res).from_bytes(res.to_bytes())
    assert (again.message_objects, again.message_objects_in_evidence_room) == (5, 3)
    r0 = next(r for r in again.robots if r.rid == "r0")
    assert (r0.frontier_with_messages, r0.frontier_changed) == (7, 2)
