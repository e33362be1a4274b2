"""The results page's claims table is the record report's, claim for claim, with a reason for
each verdict: a rerun that changes a verdict fails here until the page is rewritten."""

from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parents[3]
PAGE = ROOT / "docs/results/README.md"
REPORT = ROOT / "docs/results/record/report.md"
HEADING = "## The paper's claims"
REPORT_COLUMNS = 5  # claim, paper, ours, verdict, rule; the page adds "why"


def claim_rows(text: str) -> list[list[str]]:
    """The cells of the first table under the claims heading (header and rule line left out)."""
    lines = text.splitlines()
    if HEADING not in lines:
        raise AssertionError(f"no {HEADING!r} heading")
    rows: list[list[str]] = []
    for line in lines[lines.index(HEADING) + 1 :]:
        if line.startswith("|"):
            rows.append([cell.strip() for cell in line.strip().strip("|").split("|")])
        elif rows or line.startswith("#"):
            break
    return rows[2:]


def test_claim_rows_reads_the_first_table_under_the_heading() -> None:
    text = "\n".join(
        [
            "# t",
            "| x | y |",
            "|---|---|",
            "| before | 0 |",
            HEADING,
            "",
            "| claim | verdict |",
            "|---|---|",
            "| a − b | matches |",
            "| c | differs |",
            "",
            "| other | table |",
            "|---|---|",
            "| z | z |",
        ]
    )
    assert claim_rows(text) == [["a − b", "matches"], ["c", "differs"]]


def test_the_page_gives_the_record_reports_claims_with_a_reason_each() -> None:
    report = claim_rows(REPORT.read_text(encoding="utf-8"))
    page = claim_rows(PAGE.read_text(encoding="utf-8"))
    assert len(report) >= 15, "the record report lists fewer claims than the paper makes"
    assert [row[:REPORT_COLUMNS] for row in page] == report, (
        "docs/results/README.md's claims table is not the record report's: copy the table from "
        "docs/results/record/report.md and give each changed verdict its reason"
    )
    assert all(len(row) == REPORT_COLUMNS + 1 and len(row[-1]) > 20 for row in page), "a claim has no reason"


def test_a_changed_verdict_is_caught() -> None:
    """The comparison can fail: one verdict changed in the report no longer matches the page."""
    report = claim_rows(REPORT.read_text(encoding="utf-8"))
    page = claim_rows(PAGE.read_text(encoding="utf-8"))
    changed = [row[:] for row in report]
    changed[0][3] = "matches" if changed[0][3] != "matches" else "differs"
    assert [row[:REPORT_COLUMNS] for row in page] != changed
