"""One JSONL record per finished episode: its result, the config that made it, provenance.

A record is ``{"run_id", "status": "ok" | "failed", "error", "wall_s", "finished_at",
"config", "provenance", "result"}``. Records are appended; the last one per run id wins,
so a failed episode that succeeds on a later invocation is superseded.
"""

from __future__ import annotations

import functools
import hashlib
import json
import subprocess
import time
from collections.abc import Iterable
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

from commcp_runtime.config import RunConfig, to_dict

RECORDS_FILE = "episodes.jsonl"
Record = dict[str, Any]


def code_version() -> dict[str, str]:
    """``git rev-parse HEAD``, a dirty flag and the sha256 of ``git diff HEAD`` where available
    (an exec'd episode takes it when it ends, a forked one gets the fork server's), and the package version."""
    out = {"git": "", "git_dirty": "", "git_diff_sha256": "", "commcp_runtime": _package_version()}
    try:
        out["git"] = _git("rev-parse", "HEAD")
        diff = _git("diff", "HEAD")
        out["git_dirty"] = "yes" if diff else "no"
        out["git_diff_sha256"] = hashlib.sha256(diff.encode()).hexdigest() if diff else ""
    except (OSError, subprocess.CalledProcessError, subprocess.TimeoutExpired):
        pass
    return out


def _git(*args: str) -> str:
    root = Path(__file__).resolve().parents[2]
    return subprocess.run(
        ["git", *args], cwd=root, capture_output=True, text=True, check=True, timeout=10
    ).stdout.strip()


@functools.cache
def _package_version() -> str:
    try:
        return metadata.version("commcp-runtime")
    except metadata.PackageNotFoundError:
        return "unknown"


@functools.cache
def platform_info() -> dict[str, str]:
    """The machine and the numeric libraries an episode ran on: results are bit-identical
    for the same code, config, CPU instruction set and library builds (docs: Determinism)."""
    import platform

    cpu, flags = platform.processor() or platform.machine(), ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            key, _, value = line.partition(":")
            if key.strip() == "model name" and cpu in ("", platform.machine()):
                cpu = value.strip()
            elif key.strip() == "flags" and not flags:
                flags = value.strip()
    except OSError:
        pass
    out = {
        "cpu": cpu,
        "cpu_flags_sha256": hashlib.sha256(flags.encode()).hexdigest()[:16] if flags else "",
        "python": platform.python_version(),
    }
    for lib in ("numpy", "scipy", "open3d", "eclipse-zenoh", "torch"):
        try:
            out[lib] = metadata.version(lib)
        except metadata.PackageNotFoundError:
            out[lib] = ""
    return out


@functools.cache
def file_sha256(path: str) -> str:
    p = Path(path)
    return hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else ""


def provenance(cfg: RunConfig, code: dict[str, str] | None = None) -> dict[str, Any]:
    """``code``: the code version the episode ran (forked from a server that imported it
    earlier); by default the working tree's now."""
    from agents.process import thresholds_path

    th = thresholds_path(cfg)
    return {
        **(code or code_version()),
        "llm": f"{cfg.models.llm.backend}:{cfg.models.llm.name}",
        "vlm": f"{cfg.models.vlm.backend}:{cfg.models.vlm.name}",
        "thresholds": str(th),
        "thresholds_sha256": file_sha256(str(th)),
        "scene_sha256": file_sha256(cfg.scene.path),
        "platform": platform_info(),
    }


def make_record(
    cfg: RunConfig, result: dict[str, Any] | None, error: str, wall_s: float, code: dict[str, str] | None = None
) -> Record:
    return {
        "run_id": cfg.run,
        "status": "ok" if result is not None and not error else "failed",
        "error": error,
        "wall_s": round(wall_s, 3),
        "finished_at": time.strftime("%Y-%m-%dT%H:%M:%S"),
        "config": to_dict(cfg),
        "provenance": provenance(cfg, code),
        "result": result,
    }


@dataclass
class RecordFile:
    path: Path

    def append(self, record: Record) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        torn = self.path.exists() and self.path.stat().st_size > 0 and not self.path.read_bytes().endswith(b"\n")
        with self.path.open("a", encoding="utf-8") as fh:
            fh.write(("\n" if torn else "") + json.dumps(record, sort_keys=True) + "\n")

    def latest(self) -> dict[str, Record]:
        """The last record of every run id (unreadable lines, e.g. a torn last line, skipped)."""
        out: dict[str, Record] = {}
        for record in read_records([self.path]):
            out[str(record["run_id"])] = record
        return out

    def done(self) -> set[str]:
        return {rid for rid, rec in self.latest().items() if rec.get("status") == "ok"}


def read_records(paths: Iterable[Path]) -> list[Record]:
    records: list[Record] = []
    for path in paths:
        if not path.exists():
            continue
        for line in path.read_text(encoding="utf-8").splitlines():
            try:
                item = json.loads(line)
            except json.JSONDecodeError:
                continue
            if isinstance(item, dict) and "run_id" in item:
                records.append(item)
    return records


def ok_records(results_dir: Path) -> list[Record]:
    """The latest successful record per run id in ``results_dir``."""
    latest = RecordFile(results_dir / RECORDS_FILE).latest()
    return [r for r in latest.values() if r.get("status") == "ok" and r.get("result")]
