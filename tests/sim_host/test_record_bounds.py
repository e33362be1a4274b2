"""The sim host's record of a robot's publications is bounded whatever the robot sends
(sim_host.faults; docs/security.md, "Bounds")."""

from __future__ import annotations

import pytest

from commcp_runtime import keys
from commcp_runtime.schema import Status
from sim_host import faults
from sim_host.faults import PublicationRecord


def status(seq: int, sender: str = "r1", note: str = "") -> bytes:
    return Status(run="t", sender=sender, seq=seq, sim_time=0.0, step=0, answered=(), open=(), note=note).to_bytes()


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
