"""A full disk, for real: ``commcp up`` and ``commcp eval run`` writing into a 64 KiB tmpfs
that is already full exit 2 with one line naming the path, no traceback and no 0-byte file
(commcp_runtime.files). Skipped where this user cannot mount a tmpfs; always unmounted."""

from __future__ import annotations

import asyncio
import errno
import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from commcp_apps.launcher import ProcSpec, launch
from tests.conftest import ROOT, Children

ENOSPC = os.strerror(errno.ENOSPC)
PAGE = 4096


@pytest.fixture
def full_tmpfs(tmp_path: Path) -> Iterator[Path]:
    """A 64 KiB tmpfs filled to the last page by ``filler``; ``leave_page`` frees one."""
    mnt = tmp_path / "full"
    mnt.mkdir()
    try:
        done = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(mnt)],
                              capture_output=True, text=True, timeout=30)  # fmt: skip
    except (OSError, subprocess.TimeoutExpired) as exc:
        pytest.skip(f"cannot mount a tmpfs here: {exc}")
    if done.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {done.stderr.strip()}")
    try:
        fd = os.open(mnt / "filler", os.O_WRONLY | os.O_CREAT)
        try:
            while os.write(fd, b"\0" * PAGE):
                pass
        except OSError as exc:
            assert exc.errno == errno.ENOSPC
        finally:
            os.close(fd)
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], capture_output=True, timeout=30)


def leave_page(mnt: Path) -> None:
    filler = mnt / "filler"
    os.truncate(filler, filler.stat().st_size - PAGE)


def run(children: Children, args: list[str], timeout: float) -> tuple[int, str, str]:
    proc = children.start("-m", "commcp_apps", *args, env={"RERUN": "off", "PYTHONPATH": str(ROOT)})
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        pytest.fail(f"commcp {' '.join(args)} did not finish in {timeout} s")
    return proc.returncode, out.decode(errors="replace"), err.decode(errors="replace")


def assert_nothing_torn(mnt: Path, logs_too: bool = True) -> None:
    """No 0-byte or temporary file (a log the full disk kept empty is still a log)."""
    files = [p for p in mnt.rglob("*") if p.is_file() and p.name != "filler"]
    assert [p for p in files if p.name.endswith(".tmp")] == []
    assert [p for p in files if p.stat().st_size == 0 and (logs_too or "logs" not in p.parts)] == []


def test_up_exits_2_when_its_sim_exits_2() -> None:
    """The sim says a bad input or a disk error in one line and exits 2; so does ``up``."""
    spec = ProcSpec("sim", [sys.executable, "-c", "import sys; sys.exit(2)"], primary=True)
    assert asyncio.run(launch([spec])) == 2


@pytest.mark.slow
def test_commcp_up_into_a_full_disk(full_tmpfs: Path, children: Children) -> None:
    result = full_tmpfs / "result.json"
    args = ["up", "--robots", "2", "--seed", "3", "--run", "diskfull", "--output.results", str(result)]
    code, out, err = run(children, args, timeout=400)
    text = out + err
    assert code == 2, text[-3000:]
    assert "Traceback" not in text, text[-3000:]
    said = [line for line in text.splitlines() if ENOSPC in line]
    assert len(said) == 1 and f"cannot write {result}: {ENOSPC}" in said[0], said
    assert not result.exists()
    assert_nothing_torn(full_tmpfs)


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_eval_run_into_a_full_disk(full_tmpfs: Path, tmp_path: Path, children: Children, benchmark_data: Path) -> None:
    """One page left: the command line fits in ``commands.txt``, nothing else does; the bench
    stops on the first file it cannot write (the workers' log, as they start), kills what it
    started, and the only 0-byte file is that log."""
    leave_page(full_tmpfs)
    results = full_tmpfs / "results"
    data = benchmark_data
    args = ["eval", "run", str(results), "--quick", "--scenes", "1", "--methods", "commcp", "--jobs", "1",
            "--data", str(data), "--timeout", "600"]  # fmt: skip
    code, out, err = run(children, args, timeout=800)
    assert code == 2, (out + err)[-3000:]
    assert "Traceback" not in out + err, (out + err)[-3000:]
    lines = err.strip().splitlines()
    assert lines[-1].startswith(f"commcp eval: error: cannot write {results}/"), lines[-5:]
    assert lines[-1].endswith(f": {ENOSPC}") and sum(ENOSPC in line for line in lines) == 1, lines[-5:]
    assert (results / "commands.txt").read_text().startswith("commcp eval run ")
    assert not list((results / "episodes").glob("*.json"))  # the sim could not write its result
    assert_nothing_torn(full_tmpfs, logs_too=False)
