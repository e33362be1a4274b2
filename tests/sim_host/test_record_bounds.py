"""The sim host's record of a robot's publications is bounded whatever the robot sends
(sim_host.faults; docs/security.md, "Bounds")."""

from __future__ import annotations

import pytest

from commcp_runtime import keys
from sim_host import faults
from sim_host.faults import PublicationRecord
from tests.fakes import messages


def status(seq: int, sender: str = "r1", note: str = "") -> bytes:
    return messages.status(seq, sender, note=note).to_bytes()


KEY = keys.robot_topic("t", "r1", "status")


def test_far_future_seqs_are_dropped_and_counted() -> None:
    record = PublicationRecord("t", ["r0", "r1"])
    for s in (0, 1, 2):
        record.add(KEY, status(s))
    for k in range(1000):
        record.add(KEY, status(10**9 + k * 70_000))
    record.add(KEY, status(2 + faults.RECORD_WINDOW))  # the window's last seq
    assert record.size("r1")[0] == 4 and record.warnings.count("beyond-window") == 1000
    assert record.contiguous("r1") == 2 and record.beyond("r1") == [2 + faults.RECORD_WINDOW]


def test_the_record_of_one_robot_stops_at_its_budget(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(faults, "MAX_RECORD", 100)
    monkeypatch.setattr(faults, "MAX_RECORD_BYTES", 40_000)
    record = PublicationRecord("t", ["r0", "r1"])
    for s in range(150):
        record.add(KEY, status(s))
    assert record.size("r1")[0] == 100 and record.warnings.count("over-budget") == 50
    record = PublicationRecord("t", ["r0", "r1"])
    for s in range(150):
        record.add(KEY, status(s, note="x" * 500))
    n, size = record.size("r1")
    assert size <= 40_000 and n == record.contiguous("r1") + 1 == 40_000 // len(status(0, note="x" * 500))
    record.add(keys.robot_topic("t", "r0", "status"), status(0, "r0"))
    assert record.size("r0")[0] == 1  # another robot's record is its own


def test_what_is_dropped_for_its_seq_is_never_decoded(monkeypatch: pytest.MonkeyPatch) -> None:
    """Beyond the window, already recorded or past the budget: read from the header, not decoded."""
    monkeypatch.setattr(faults, "MAX_RECORD", 3)
    record = PublicationRecord("t", ["r0", "r1"])
    for s in (0, 1, 2):
        record.add(KEY, status(s))

    def no_decoding(payload: bytes) -> None:
        raise AssertionError("decoded")

    monkeypatch.setattr(faults, "decode_any", no_decoding)
    record.add(KEY, status(10**9))
    record.add(KEY, status(1, note="another"))
    record.add(KEY, status(3))
    assert record.warnings.counts == {"beyond-window": 1, "over-budget": 1}
    assert record.size("r1")[0] == 3


def test_a_full_record_makes_room_for_lower_seqs(monkeypatch: pytest.MonkeyPatch) -> None:
    """A flood at seqs the robot has not reached fills its record; the robot's own
    publications, at lower seqs, are recorded all the same (the highest are dropped for them)."""
    monkeypatch.setattr(faults, "MAX_RECORD", 100)
    record = PublicationRecord("t", ["r0", "r1"])
    for s in range(5000, 5200):
        record.add(KEY, status(s))
    assert record.size("r1")[0] == 100 and record.beyond("r1") == list(range(5000, 5100))
    for s in range(60):
        record.add(KEY, status(s))
    assert record.contiguous("r1") == 59 and record.beyond("r1") == list(range(5000, 5040))
    assert record.warnings.count("over-budget") == 100 + 60
    record.add(KEY, status(5300))  # higher than every seq held: nothing is dropped for it
    assert record.size("r1")[0] == 100 and record.warnings.count("over-budget") == 161
