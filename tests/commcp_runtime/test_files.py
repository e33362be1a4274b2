"""Disk errors (commcp_runtime.files): a full disk is one CommCPError naming the path, and
leaves no 0-byte, half-written or torn file behind. The full disk is simulated in-process:
``os.write`` to a file under the test's directory writes a few bytes, then raises ENOSPC."""

from __future__ import annotations

import errno
import io
import os
import re
from collections.abc import Callable
from pathlib import Path

import pytest

from commcp_runtime.errors import CommCPError
from commcp_runtime.files import append_text, close_log, disk_errors, log_error, write_atomic, write_log_line

ENOSPC = os.strerror(errno.ENOSPC)


def fill_disk(monkeypatch: pytest.MonkeyPatch, under: Path, room: int = 3) -> None:
    """From now on, the disk under ``under`` takes ``room`` more bytes per open file, then is full."""
    real: Callable[[int, bytes], int] = os.write
    taken: dict[int, int] = {}

    def write(fd: int, data: bytes) -> int:
        try:
            target = os.readlink(f"/proc/self/fd/{fd}")
        except OSError:
            target = ""
        if not target.startswith(str(under)):
            return real(fd, data)
        left = room - taken.get(fd, 0)
        if left <= 0:
            raise OSError(errno.ENOSPC, ENOSPC)
        n = real(fd, bytes(data[:left]))
        taken[fd] = taken.get(fd, 0) + n
        return n

    monkeypatch.setattr(os, "write", write)


def test_write_atomic_writes_the_whole_file_and_keeps_its_mode(tmp_path: Path) -> None:
    path = tmp_path / "sub" / "result.json"
    write_atomic(path, "first\n")
    assert path.read_text() == "first\n"
    path.chmod(0o640)
    write_atomic(path, b"second\n")
    assert path.read_bytes() == b"second\n" and path.stat().st_mode & 0o777 == 0o640
    assert sorted(p.name for p in path.parent.iterdir()) == ["result.json"]  # no temporary left


def test_write_atomic_on_a_full_disk_leaves_no_file_and_names_the_path(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    old, new = tmp_path / "old.json", tmp_path / "new.json"
    old.write_text('{"kept": true}\n')
    fill_disk(monkeypatch, tmp_path)
    for path in (old, new):
        with pytest.raises(CommCPError) as err:
            write_atomic(path, '{"a much longer result": 1}\n')
        assert str(err.value) == f"cannot write {path}: {ENOSPC}"
    assert old.read_text() == '{"kept": true}\n'  # the old file, whole
    assert sorted(p.name for p in tmp_path.iterdir()) == ["old.json"]  # no 0-byte file, no temporary


def test_append_text_is_whole_or_not_at_all(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    records, fresh = tmp_path / "episodes.jsonl", tmp_path / "chaos.jsonl"
    append_text(records, '{"run_id": "a"}\n')
    fill_disk(monkeypatch, tmp_path)
    for path in (records, fresh):
        with pytest.raises(CommCPError, match=f"^cannot write {re.escape(str(path))}: {ENOSPC}$"):
            append_text(path, '{"run_id": "b", "result": "long enough to fill it"}\n')
    assert records.read_text() == '{"run_id": "a"}\n'  # no torn line
    assert not fresh.exists()  # not left at 0 bytes


def test_disk_errors_names_the_path_and_the_reason(tmp_path: Path) -> None:
    gone = tmp_path / "gone"
    with pytest.raises(CommCPError) as err, disk_errors(gone, "write the report into"):
        (gone / "report.md").write_text("x")
    assert str(err.value) == f"cannot write the report into {gone}: No such file or directory"


def test_a_result_or_record_on_a_full_disk_is_a_commcp_error(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The sim's result file and the bench's record file, the two writers the issue saw fail."""
    from commcp_apps.evaluation.records import EpisodeRecord, RecordFile
    from sim_host.episode import write_result

    result = tmp_path / "episodes" / "r.json"
    records = RecordFile(tmp_path / "episodes.jsonl")
    monkeypatch.setattr("sim_host.episode.to_json", lambda _result: {"questions": ["a whole episode"]})
    fill_disk(monkeypatch, tmp_path)
    with pytest.raises(CommCPError, match=f"^cannot write {re.escape(str(result))}: {ENOSPC}$"):
        write_result(result, object())  # type: ignore[arg-type]
    with pytest.raises(CommCPError, match=f"^cannot write {re.escape(str(records.path))}: {ENOSPC}$"):
        records.append(EpisodeRecord.from_json({"run_id": "r", "status": "failed", "error": "x"}))
    assert [p.name for p in tmp_path.rglob("*") if p.is_file()] == []


def test_a_log_line_the_disk_cannot_take_is_dropped_and_its_error_kept() -> None:
    """A child's output never blocks on a full disk; the owner stops on the kept error."""

    class FullLog(io.StringIO):
        name = "/results/logs/workers.log"

        def write(self, text: str) -> int:
            if "ready" in text:
                raise OSError(errno.ENOSPC, ENOSPC)
            return super().write(text)

    log = FullLog()
    write_log_line(log, "[w] up\n")
    assert log_error(log) is None
    for _ in range(3):
        write_log_line(log, "[w] ready\n")  # no exception
    close_log(log)
    err = log_error(log)
    assert err is not None and str(err) == f"cannot write /results/logs/workers.log: {ENOSPC}"
