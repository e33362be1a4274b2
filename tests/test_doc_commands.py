"""The commands the documentation tells a user to run, run as written, so a recipe cannot rot.

A fenced block is run when the line just before its opening fence is an HTML comment
(invisible once rendered) of this form:

    <!-- doc-test: sequence -->            each line in turn; each must exit 0
    <!-- doc-test: together until=sim -->  every line at once, each a process of its own (as on
                                           the hosts of a site); the block passes when the line
                                           running ``commcp sim`` exits 0, the rest are then stopped
    ... slow -->                           in the slow lane (``-m slow``)

In a block, blank lines and ``#`` comments are skipped, a ``host$`` prompt is dropped. The
blocks of one file run in order in one scratch directory holding a copy of ``deploy/``, so
what one block writes (``deploy/certs``) the next one reads. The test's only liberties,
so that the commands stay the user's:

* ``commcp`` is this interpreter's ``-m commcp_apps``;
* the site's address ``192.168.1.10`` is ``127.0.0.1`` and its port ``7447`` a free port, in
  the commands and in the copied manifests; ``commcp deploy certs`` also gets
  ``--router-listen tls/127.0.0.1:PORT``, so the router listens on loopback only;
* ``commcp sim`` and ``commcp agent`` get ``--time.t_max=5``: a short episode.
"""

from __future__ import annotations

import os
import re
import shlex
import shutil
import socket
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import pytest

from tests.conftest import ROOT, stop_process_groups

MARKER = re.compile(r"^<!--\s*doc-test:\s*(?P<spec>[^>]*?)\s*-->\s*$")
FENCE = re.compile(r"^```")
PROMPT = re.compile(r"^\w+\$\s+")
SITE_ADDRESS, SITE_PORT = "192.168.1.10", "7447"
T_MAX = "--time.t_max=5"
DOCUMENTS = ("README.md", "deploy/README.md", *(f"docs/{p.name}" for p in sorted((ROOT / "docs").glob("*.md"))))


@dataclass(frozen=True)
class Block:
    path: str
    line: int  # of the opening fence
    mode: str  # sequence | together
    until: str  # together: the subcommand whose exit ends the block
    slow: bool
    commands: tuple[str, ...]

    @property
    def name(self) -> str:
        return f"{self.path}:{self.line}"


def marked_blocks(path: str, text: str) -> list[Block]:
    """The fenced blocks of ``text`` that a ``doc-test`` comment marks, in order."""
    lines = text.splitlines()
    blocks = []
    for i, line in enumerate(lines):
        found = MARKER.match(line)
        if not found:
            continue
        words = found["spec"].split()
        if not words or words[0] not in ("sequence", "together"):
            raise ValueError(f"{path}:{i + 1}: doc-test wants sequence or together, got {found['spec']!r}")
        if i + 1 >= len(lines) or not FENCE.match(lines[i + 1]):
            raise ValueError(f"{path}:{i + 1}: a doc-test comment must stand just before a fenced block")
        options = dict(w.split("=", 1) for w in words[1:] if "=" in w)
        body: list[str] = []
        for row in lines[i + 2 :]:
            if FENCE.match(row):
                break
            row = PROMPT.sub("", row.strip())
            if row and not row.startswith("#"):
                body.append(row)
        blocks.append(Block(path, i + 2, words[0], options.get("until", "sim"), "slow" in words[1:], tuple(body)))
    return blocks


def all_blocks() -> list[Block]:
    return [b for doc in DOCUMENTS for b in marked_blocks(doc, (ROOT / doc).read_text())]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def localize(text: str, port: int) -> str:
    return text.replace(f"{SITE_ADDRESS}:{SITE_PORT}", f"127.0.0.1:{port}").replace(SITE_ADDRESS, "127.0.0.1")


def argv(command: str, port: int) -> list[str]:
    """One documented command line as the test runs it (the rewrites of the module docstring)."""
    words = shlex.split(localize(command, port), comments=True)
    if words[:1] == ["commcp"]:
        words = [sys.executable, "-m", "commcp_apps", *words[1:]]
        sub = words[3:5]
        if sub == ["deploy", "certs"]:
            words += ["--router-listen", f"tls/127.0.0.1:{port}"]
        elif sub[:1] in (["sim"], ["agent"]):
            words.append(T_MAX)
    return words


def scratch(tmp: Path, port: int) -> Path:
    """A directory to run a document's blocks in: a copy of ``deploy/`` (certificates left
    out), its manifests pointed at the loopback site."""
    shutil.copytree(ROOT / "deploy", tmp / "deploy", ignore=shutil.ignore_patterns("certs"))
    for toml in (tmp / "deploy").glob("*.toml"):
        toml.write_text(localize(toml.read_text(), port))
    return tmp


def environment() -> dict[str, str]:
    path = os.pathsep.join(p for p in (str(ROOT), os.environ.get("PYTHONPATH", "")) if p)
    return {**os.environ, "PYTHONPATH": path, "PYTHONUNBUFFERED": "1", "HF_HUB_OFFLINE": "1"}


def tail(path: Path, chars: int = 1500) -> str:
    return path.read_text(errors="replace")[-chars:] if path.exists() else "(no output)"


def run_block(block: Block, cwd: Path, port: int, timeout_s: float) -> None:
    logs = cwd / "logs"
    logs.mkdir(exist_ok=True)
    if block.mode == "sequence":
        for n, command in enumerate(block.commands):
            log = logs / f"{block.line}-{n}.log"
            with log.open("wb") as written:
                done = subprocess.run(
                    argv(command, port), cwd=cwd, env=environment(), stdout=written, stderr=subprocess.STDOUT,
                    timeout=timeout_s, check=False,
                )  # fmt: skip
            assert done.returncode == 0, f"{block.name}: `{command}` exited {done.returncode}\n{tail(log)}"
        return
    procs: list[subprocess.Popen[bytes]] = []
    names: list[tuple[str, Path]] = []
    files = []
    try:
        ending = None
        for n, command in enumerate(block.commands):
            log = logs / f"{block.line}-{n}.log"
            out = log.open("wb")
            files.append(out)
            words = argv(command, port)
            proc = subprocess.Popen(
                words, cwd=cwd, env=environment(), stdout=out, stderr=subprocess.STDOUT, start_new_session=True
            )
            procs.append(proc)
            names.append((command, log))
            if ending is None and words[3:4] == [block.until]:
                ending = proc
        assert ending is not None, f"{block.name}: no line runs `commcp {block.until}`"
        deadline = time.monotonic() + timeout_s
        while ending.poll() is None and time.monotonic() < deadline:
            time.sleep(0.5)
        report = "\n".join(
            f"--- `{c}` ({'running' if p.poll() is None else p.returncode}):\n{tail(log)}"
            for (c, log), p in zip(names, procs, strict=True)
        )
        what = f"{block.name}: `commcp {block.until}`"
        assert ending.returncode is not None, f"{what} still running after {timeout_s} s\n{report}"
        assert ending.returncode == 0, f"{what} exited {ending.returncode}\n{report}"
    finally:
        stop_process_groups(procs, grace_s=10.0)
        for out in files:
            out.close()


def test_the_marker_parser_reads_modes_prompts_and_comments() -> None:
    text = (
        "x\n<!-- doc-test: together until=sim slow -->\n```bash\n# a comment\na$ commcp router  # x\n\n"
        "b$ commcp sim\n```\n"
    )
    (block,) = marked_blocks("t.md", text)
    assert (block.mode, block.until, block.slow, block.line) == ("together", "sim", True, 3)
    assert block.commands == ("commcp router  # x", "commcp sim")
    assert argv(block.commands[0], 9)[1:] == ["-m", "commcp_apps", "router"]
    assert argv("commcp sim --connect tls/192.168.1.10:7447", 9)[-2:] == ["tls/127.0.0.1:9", T_MAX]
    with pytest.raises(ValueError, match="sequence or together"):
        marked_blocks("t.md", "<!-- doc-test: maybe -->\n```\nx\n```\n")


def test_the_documents_mark_their_recipes() -> None:
    marked = {b.path for b in all_blocks()}
    assert "deploy/README.md" in marked


def processes(commands: list[list[str]]) -> set[tuple[str, str]]:
    """(subcommand, model or robot) of each process command line, the router left out."""
    found = set()
    for words in commands:
        sub = words[words.index("commcp_apps") + 1]
        if sub == "router":
            continue
        who = next((words[i + 1] for i, w in enumerate(words[:-1]) if w in ("--model", "--robot")), "")
        found.add((sub, who))
    return found


def test_deploy_by_hand_starts_what_deploy_up_starts(tmp_path: Path) -> None:
    """The cheap check of the by-hand recipe: it starts every process that ``deploy up``
    starts on the site's hosts (the same workers for the run's models, every robot)."""
    blocks = marked_blocks("deploy/README.md", (ROOT / "deploy/README.md").read_text())
    certs = next(b for b in blocks if any("deploy certs" in c for c in b.commands))
    by_hand = next(b for b in blocks if b.mode == "together")
    port = free_port()
    cwd = scratch(tmp_path, port)
    run_block(certs, cwd, port, timeout_s=60)
    dry: list[list[str]] = []
    for host in ("a", "b"):
        done = subprocess.run(
            argv(f"commcp deploy up deploy/site.toml --host {host} --dry-run", port),
            cwd=cwd, env=environment(), capture_output=True, text=True, timeout=60, check=True,
        )  # fmt: skip
        dry += [shlex.split(line.split(": ", 1)[1]) for line in done.stdout.splitlines() if "-m commcp_apps" in line]
    assert processes([argv(c, port) for c in by_hand.commands]) == processes(dry)


@pytest.mark.slow
@pytest.mark.timeout(900)
@pytest.mark.parametrize("doc", sorted({b.path for b in all_blocks()}))
def test_documented_commands_run(doc: str, tmp_path: Path) -> None:
    port = free_port()
    cwd = scratch(tmp_path, port)
    for block in marked_blocks(doc, (ROOT / doc).read_text()):
        run_block(block, cwd, port, timeout_s=600 if block.mode == "together" else 120)


@pytest.mark.parametrize("doc", sorted({b.path for b in all_blocks() if not b.slow}))
def test_fast_documented_commands_run(doc: str, tmp_path: Path) -> None:
    """The blocks not marked slow, on their own (each file's in order)."""
    port = free_port()
    cwd = scratch(tmp_path, port)
    for block in marked_blocks(doc, (ROOT / doc).read_text()):
        if not block.slow:
            run_block(block, cwd, port, timeout_s=120)
