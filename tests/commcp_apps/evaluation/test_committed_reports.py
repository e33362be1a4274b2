"""Committed reports are what `commcp eval report` gives on their committed records, byte for
byte, whatever directory the records are unpacked into and whatever order they are in."""

from __future__ import annotations

import gzip
import re
import shutil
from pathlib import Path

import pytest

from commcp_apps.evaluation.records import RECORDS_FILE
from commcp_apps.evaluation.report import write_report

ROOT = Path(__file__).resolve().parents[3]
# Results directories whose report.md is the current report code's output on their records.
SWEEP_LEVELS = ("oracle-llm-weak", "oracle", "oracle-llm-strong", "oracle-llm-overconfident")
REPRODUCIBLE = [
    ROOT / "tests/data/report-slice",
    ROOT / "docs/results/record",  # the benchmark of record: 1,540 records, about 10 s
    *(ROOT / "docs/results/record/sweep" / level for level in SWEEP_LEVELS),
]
CARRIED = ("oracle_tour.json", "commands.txt")


def unpack(source: Path, into: Path) -> None:
    """The records (gzipped or not, in reverse order) and the files a report reads."""
    packed = source / f"{RECORDS_FILE}.gz"
    text = gzip.decompress(packed.read_bytes()).decode() if packed.exists() else (source / RECORDS_FILE).read_text()
    into.mkdir(parents=True)
    (into / RECORDS_FILE).write_text("".join(reversed(text.splitlines(keepends=True))))
    for name in CARRIED:
        if (source / name).exists():
            shutil.copy(source / name, into / name)


@pytest.mark.parametrize("source", REPRODUCIBLE, ids=lambda p: str(p.relative_to(ROOT)))
def test_the_committed_report_is_rebuilt_byte_for_byte(source: Path, tmp_path: Path) -> None:
    target = tmp_path / "elsewhere" / source.name
    unpack(source, target)
    rebuilt = write_report(target).read_text()
    expected = (source / "report.md").read_text()
    assert rebuilt == expected, f"{source}: the report code changed what it gives: see {source / 'README.md'}"
    assert "## The paper's claims" in rebuilt


def test_a_changed_record_changes_the_report(tmp_path: Path) -> None:
    """The comparison can fail: one episode's success rate changed gives another report."""
    source = REPRODUCIBLE[0]
    target = tmp_path / "changed"
    unpack(source, target)
    lines = (target / RECORDS_FILE).read_text().splitlines(keepends=True)
    assert '"success_rate": 0.0' not in lines[0]
    lines[0] = re.sub(r'"success_rate": [0-9.]+', '"success_rate": 0.0', lines[0], count=1)
    (target / RECORDS_FILE).write_text("".join(lines))
    assert write_report(target).read_text() != (source / "report.md").read_text()
