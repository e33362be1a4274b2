"""Every file the code's docstrings and comments or the docs cite is in the repository, and
nothing cites a document from outside it (the docs are self-contained)."""

from __future__ import annotations

import re
from pathlib import Path

from tests.conftest import ROOT

TOP = (
    "commcp_runtime",
    "agents",
    "sim_host",
    "inference_worker",
    "commcp_apps",
    "tests",
    "bench",
    "deploy",
    "docs",
    "scripts",
    ".ci",
)
SUBPACKAGES = ("schema", "mapping", "evaluation", "world", "benchmark", "backends", "viz")
REF = re.compile(r"(?<![\w./<>-])((?:[\w.-]+/)+[\w.-]+\.(?:py|md|toml|json5|sh))(?![\w/])")
OUTSIDE = re.compile(r"DESIGN(?:\.md| §|'s)|\.\./shared|REFERENCE\.md|STYLE\.md")


def sources() -> list[Path]:
    files = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md")), *sorted((ROOT / "deploy").rglob("*.md"))]
    for top in TOP:
        if top not in ("docs", "deploy"):
            files += sorted((ROOT / top).rglob("*.py"))
    return files


# Directories that commands write into (git-ignored): a path there names an output, not a file of the repository.
GENERATED = ("deploy/certs/",)


def resolves(ref: str, cited_in: Path) -> bool:
    if ref.startswith(GENERATED):
        return True
    first = ref.split("/")[0]
    if first in TOP:
        return (ROOT / ref).exists()
    if first in SUBPACKAGES:
        return any((ROOT / top / ref).exists() for top in TOP) or (cited_in.parent / ref).exists()
    return True  # a path inside a data or results directory (DIR/test/scene_000.json ...)


def test_every_cited_repository_file_exists() -> None:
    missing = []
    for path in sources():
        if path.name == "test_docs.py":
            continue
        for number, line in enumerate(path.read_text(errors="replace").splitlines(), 1):
            for ref in REF.findall(line):
                if not resolves(ref, path):
                    missing.append(f"{path.relative_to(ROOT)}:{number}: {ref}")
    assert not missing, "\n".join(missing)


def test_nothing_cites_documents_outside_the_repository() -> None:
    outside = [
        f"{path.relative_to(ROOT)}:{number}: {line.strip()}"
        for path in sources()
        if path.name != "test_docs.py"
        for number, line in enumerate(path.read_text(errors="replace").splitlines(), 1)
        if OUTSIDE.search(line)
    ]
    assert not outside, "\n".join(outside)


def test_the_reference_checker_finds_a_missing_file() -> None:
    assert REF.findall("see `agents/nothing_here.py` and sim_host/process.py") == [
        "agents/nothing_here.py",
        "sim_host/process.py",
    ]
    assert not resolves("agents/nothing_here.py", ROOT / "README.md")
    assert resolves("sim_host/process.py", ROOT / "README.md")


LINK = re.compile(r"\]\(([^)#\s]+)(?:#[^)]*)?\)")  # a Markdown link's target, without its #anchor


def broken_links(path: Path) -> list[str]:
    """Relative Markdown links of ``path`` whose target is not in the repository."""
    return [
        target
        for target in LINK.findall(path.read_text(errors="replace"))
        if not target.startswith(("http://", "https://", "mailto:")) and not (path.parent / target).exists()
    ]


def test_every_relative_markdown_link_resolves() -> None:
    broken = [
        f"{path.relative_to(ROOT)}: {target}"
        for path in sources()
        if path.suffix == ".md"
        for target in broken_links(path)
    ]
    assert not broken, "\n".join(broken)


def test_the_link_checker_finds_a_broken_link(tmp_path: Path) -> None:
    (tmp_path / "there.md").write_text("x")
    doc = tmp_path / "doc.md"
    doc.write_text("[a](there.md) [b](missing/report.md#top) [c](https://example.org/x.md) [d](#anchor)")
    assert broken_links(doc) == ["missing/report.md"]
