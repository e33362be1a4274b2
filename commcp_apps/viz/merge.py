"""Join the per-process parts of a ``--rerun save PATH.rrd`` run into PATH.rrd.

``rerun rrd merge`` (the CLI of the rerun-sdk package, next to ``sys.executable``) keeps
every store, the default blueprint included. Without the CLI a Python merge through
``rerun.chunk`` keeps the recording's chunks but not the blueprint.
"""

from __future__ import annotations

import logging
import shutil
import subprocess
import sys
from pathlib import Path

from commcp_runtime.viz.sink import APPLICATION_ID

log = logging.getLogger("viz")
MERGE_TIMEOUT_S = 300.0


def parts_dir(target: str | Path) -> Path:
    return Path(f"{target}.parts")


def clear_parts(target: str | Path) -> None:
    """Remove parts left by an earlier run into the same file."""
    shutil.rmtree(parts_dir(target), ignore_errors=True)


def rerun_cli() -> Path | None:
    beside = Path(sys.executable).parent / "rerun"
    if beside.exists():
        return beside
    found = shutil.which("rerun")
    return Path(found) if found else None


def merge_cli(cli: Path, parts: list[Path], target: Path) -> None:
    argv = [str(cli), "rrd", "merge", *map(str, parts), "-o", str(target)]
    done = subprocess.run(argv, capture_output=True, text=True, timeout=MERGE_TIMEOUT_S, check=False)
    if done.returncode != 0:
        raise RuntimeError(f"rerun rrd merge exited {done.returncode}: {done.stderr.strip()[-500:]}")


def merge_python(parts: list[Path], target: Path, run: str) -> None:
    from rerun.chunk import LazyChunkStream, RrdReader

    streams = [RrdReader(p).stream() for p in parts]
    LazyChunkStream.merge(*streams).write_rrd(target, application_id=APPLICATION_ID, recording_id=run)


def merge_parts(target: str | Path, run: str) -> Path | None:
    """Merge ``target``.parts/*.rrd into ``target``; the parts go once merged."""
    out, folder = Path(target), parts_dir(target)
    parts = sorted(folder.glob("*.rrd"))
    if not parts:
        log.warning("rerun: no parts under %s; %s not written", folder, out)
        return None
    out.parent.mkdir(parents=True, exist_ok=True)
    cli = rerun_cli()
    try:
        if cli is not None:
            merge_cli(cli, parts, out)
        else:
            log.warning("rerun: no `rerun` CLI found; merging in Python (the default blueprint is not kept)")
            merge_python(parts, out, run)
    except (OSError, RuntimeError, subprocess.TimeoutExpired, ValueError) as exc:
        log.warning("rerun: merging %d parts into %s failed (%s); the parts stay in %s", len(parts), out, exc, folder)
        return None
    shutil.rmtree(folder, ignore_errors=True)
    return out
