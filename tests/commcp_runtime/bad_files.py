"""Bad versions of the files a user points a command at, and the check of a command's
one-line error, shared by the bad-input tests."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from tests.conftest import ROOT

# Kinds of bad file common to every JSON input; each test adds its own wrong shapes.
COMMON_KINDS = ("missing", "directory", "empty", "garbage-bytes", "text", "truncated", "json-list", "nan")


def write_bad(folder: Path, name: str, kind: str, good: str) -> Path:
    """``folder/name`` made bad in the way ``kind`` says (``good``: a valid file's text)."""
    path = folder / name
    if kind == "missing":
        return path
    if kind == "directory":
        path.mkdir()
        return path
    contents = {
        "empty": b"",
        "garbage-bytes": b"\x89PNG\r\n\x1a\n\xff\xfe\x00\x01garbage",
        "text": b"hello, this is not JSON\n",
        "truncated": good.encode()[: len(good) // 2],
        "json-list": b"[1, 2, 3]\n",
        "nan": b'{"format": NaN}\n',
    }
    path.write_bytes(contents[kind])
    return path


def run_commcp(*args: str, timeout: float = 120.0) -> subprocess.CompletedProcess[str]:
    """``python -m commcp_apps ARGS`` from the repository root."""
    return subprocess.run(
        [sys.executable, "-m", "commcp_apps", *args], cwd=ROOT, capture_output=True, text=True, timeout=timeout
    )


def assert_one_line_error(done: subprocess.CompletedProcess[str], path: Path | str) -> str:
    """Exit code 2 and exactly one line on stderr, naming ``path``, no traceback."""
    lines = [line for line in done.stderr.splitlines() if line.strip()]
    assert "Traceback" not in done.stderr + done.stdout, done.stderr
    assert done.returncode == 2, (done.returncode, done.stderr)
    assert len(lines) == 1, lines
    assert f"{path}: " in lines[0], lines[0]
    return lines[0]
