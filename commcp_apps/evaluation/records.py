"""The bench's records, read and written here only: one per episode, one per chaos kill.

An episode's record (:class:`EpisodeRecord`) is the JSON object ``{"run_id", "status": "ok"
| "failed", "error", "wall_s", "finished_at", "config", "provenance", "result"}``, with
``restarts`` (and ``chaos_kills`` under ``--chaos-every``) added by the bench, one line of
``episodes.jsonl``. Records are appended; the last one per run id wins, so a failed episode
that succeeds on a later invocation is superseded. ``result`` stays the sim's
``EpisodeResult`` as JSON; :class:`ResultSummary` is what the evaluation reads of it.
"""

from __future__ import annotations

import functools
import hashlib
import json
import subprocess
import time
from collections.abc import Iterable
from dataclasses import dataclass, field, fields
from importlib import metadata
from pathlib import Path
from typing import Any

from commcp_runtime.config import RunConfig, to_dict
from commcp_runtime.files import append_text

RECORDS_FILE = "episodes.jsonl"
OK, FAILED = "ok", "failed"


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
    return {**out, **lock_info()}


def lock_info() -> dict[str, str]:
    """``lock``: the sha256 of the ``requirements.lock`` the environment was installed from
    (``""`` where it was not installed by ``scripts/install.sh``); ``lock_drift``: how many of
    the lock's packages are installed at another version or missing since (``""`` when none;
    checked against the tree's lock where it is the one installed)."""
    from commcp_apps.lockfile import LOCK, Lock, environment_drift, environment_lock

    sha = environment_lock()
    if not sha or not LOCK.is_file():
        return {"lock": sha, "lock_drift": ""}
    lock = Lock.read(LOCK)
    if lock.sha256 != sha:
        return {"lock": sha, "lock_drift": "the tree's requirements.lock is another (rerun scripts/install.sh)"}
    drift = environment_drift(lock)
    return {"lock": sha, "lock_drift": f"{len(drift)} package(s): {', '.join(drift[:5])}" if drift else ""}


@functools.cache
def file_sha256(path: str) -> str:
    p = Path(path)
    return hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else ""


@dataclass(frozen=True)
class Provenance:
    """Where an episode's result came from: code, models, thresholds, scene, machine.

    ``None``: a field the record lacks (records of older code); it is not written back.
    """

    git: str | None = None
    git_dirty: str | None = None  # "yes" | "no" ("" where git was unavailable)
    git_diff_sha256: str | None = None
    commcp_runtime: str | None = None  # the package's version
    llm: str | None = None  # "<backend>:<name>"
    vlm: str | None = None
    thresholds: str | None = None  # the thresholds file's path
    thresholds_sha256: str | None = None
    scene_sha256: str | None = None
    platform: dict[str, str] | None = None  # see platform_info

    @classmethod
    def from_json(cls, data: object) -> Provenance:
        if not isinstance(data, dict):
            return cls()
        known = {f.name for f in fields(cls) if f.name != "platform"}
        values: dict[str, Any] = {k: str(v) for k, v in data.items() if k in known and v is not None}
        platform = data.get("platform")
        if isinstance(platform, dict):
            values["platform"] = {str(k): str(v) for k, v in platform.items()}
        return cls(**values)

    def to_json(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in fields(self) if getattr(self, f.name) is not None}


@dataclass(frozen=True)
class RecordConfig:
    """The config an episode ran with, as ``to_dict`` of its ``RunConfig`` wrote it (``data``,
    written back as is), with the settings the evaluation reads as typed properties."""

    data: dict[str, Any] = field(default_factory=dict)

    @property
    def seed(self) -> int:
        return int(self.data["seed"])

    @property
    def scene_path(self) -> str:
        return str(self.data["scene"].get("path", ""))

    @property
    def robots(self) -> int:
        return int(self.data["robots"]["count"])

    @property
    def message_rate(self) -> float:
        return float(self.data["time"]["message_rate"])

    def setting(self, dotted: str) -> Any:
        """The recorded value of ``section.key`` as it was written (``time.t_max``...)."""
        value: Any = self.data
        for part in dotted.split("."):
            value = value[part]
        return value


@dataclass(frozen=True)
class QuestionOutcome:
    correct: bool
    time_answered: float  # s (negative: never answered)
    qtype: str  # "?" where the result names none


@dataclass(frozen=True)
class ResultSummary:
    """What the evaluation reads of an episode result (the sim's, or an oracle tour's)."""

    method: str
    t_max: float
    area_m2: float
    success_rate: float
    completion_time: float
    ntc: float
    messages: int  # charged publications, summed over robots: calibrated messages + shared answers
    backend: str  # "" where the result names none
    questions: tuple[QuestionOutcome, ...]
    answers_shared: int | None = None  # of ``messages``; None: the result predates counting them apart

    @classmethod
    def of(cls, result: dict[str, Any]) -> ResultSummary:
        return cls(
            method=str(result["method"]),
            t_max=float(result["t_max"]),
            area_m2=float(result["area_m2"]),
            success_rate=float(result["success_rate"]),
            completion_time=float(result["completion_time"]),
            ntc=float(result["ntc"]),
            # A result's messages_sent excluded shared answers once they were counted apart
            # (answers_shared); before, it counted both. Either way: every charged publication.
            messages=sum(int(r["messages_sent"]) + int(r.get("answers_shared", 0)) for r in result["robots"]),
            backend=str(result.get("backend", "")),
            questions=tuple(
                QuestionOutcome(bool(q["correct"]), float(q["time_answered"]), str(q.get("qtype", "?")))
                for q in result["questions"]
            ),
            answers_shared=(
                sum(int(r["answers_shared"]) for r in result["robots"])
                if all("answers_shared" in r for r in result["robots"]) and result["robots"]
                else None
            ),
        )


@dataclass(frozen=True)
class EpisodeRecord:
    """One episode's line of ``episodes.jsonl`` (fields an older record lacks read as the defaults)."""

    run_id: str
    status: str = FAILED  # OK | FAILED
    error: str = ""
    wall_s: float = 0.0  # processes started to result
    finished_at: str = ""
    config: RecordConfig = field(default_factory=RecordConfig)
    provenance: Provenance = field(default_factory=Provenance)
    result: dict[str, Any] | None = None  # the EpisodeResult as JSON; None for a failed episode
    restarts: dict[str, int] | None = None  # processes restarted by their policy (set by the bench)
    chaos_kills: list[str] | None = None  # the processes chaos killed (under --chaos-every)

    @property
    def succeeded(self) -> bool:
        """Finished with a result (what a report counts)."""
        return self.status == OK and bool(self.result)

    @functools.cached_property
    def summary(self) -> ResultSummary:
        if self.result is None:
            raise ValueError(f"record {self.run_id} holds no result")
        return ResultSummary.of(self.result)

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> EpisodeRecord:
        result, restarts, kills = data.get("result"), data.get("restarts"), data.get("chaos_kills")
        return cls(
            run_id=str(data["run_id"]),
            status=str(data.get("status", "")),
            error=str(data.get("error", "")),
            wall_s=float(data.get("wall_s", 0.0)),
            finished_at=str(data.get("finished_at", "")),
            config=RecordConfig(data["config"] if isinstance(data.get("config"), dict) else {}),
            provenance=Provenance.from_json(data.get("provenance")),
            result=result if isinstance(result, dict) else None,
            restarts={str(k): int(v) for k, v in restarts.items()} if isinstance(restarts, dict) else None,
            chaos_kills=[str(k) for k in kills] if isinstance(kills, list) else None,
        )

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "run_id": self.run_id,
            "status": self.status,
            "error": self.error,
            "wall_s": self.wall_s,
            "finished_at": self.finished_at,
            "config": self.config.data,
            "provenance": self.provenance.to_json(),
            "result": self.result,
        }
        if self.restarts is not None:
            out["restarts"] = self.restarts
        if self.chaos_kills is not None:
            out["chaos_kills"] = self.chaos_kills
        return out


def provenance(cfg: RunConfig, code: dict[str, str] | None = None) -> Provenance:
    """``code``: the code version the episode ran (forked from a server that imported it
    earlier); by default the working tree's now."""
    from agents.threshold_files import thresholds_path

    th = thresholds_path(cfg)
    return Provenance.from_json(
        {
            **(code or code_version()),
            "llm": f"{cfg.models.llm.backend}:{cfg.models.llm.name}",
            "vlm": f"{cfg.models.vlm.backend}:{cfg.models.vlm.name}",
            "thresholds": str(th),
            "thresholds_sha256": file_sha256(str(th)),
            "scene_sha256": file_sha256(cfg.scene.source_path()),
            "platform": platform_info(),
        }
    )


def make_record(
    cfg: RunConfig, result: dict[str, Any] | None, error: str, wall_s: float, code: dict[str, str] | None = None
) -> EpisodeRecord:
    return EpisodeRecord(
        run_id=cfg.run,
        status=OK if result is not None and not error else FAILED,
        error=error,
        wall_s=round(wall_s, 3),
        finished_at=time.strftime("%Y-%m-%dT%H:%M:%S"),
        config=RecordConfig(to_dict(cfg)),
        provenance=provenance(cfg, code),
        result=result,
    )


@dataclass
class RecordFile:
    path: Path

    def append(self, record: EpisodeRecord) -> None:
        torn = self.path.exists() and self.path.stat().st_size > 0 and not self.path.read_bytes().endswith(b"\n")
        append_text(self.path, ("\n" if torn else "") + json.dumps(record.to_json(), sort_keys=True) + "\n")

    def latest(self) -> dict[str, EpisodeRecord]:
        """The last record of every run id (unreadable lines, e.g. a torn last line, skipped)."""
        out: dict[str, EpisodeRecord] = {}
        for record in read_records([self.path]):
            out[record.run_id] = record
        return out

    def done(self) -> set[str]:
        return {rid for rid, rec in self.latest().items() if rec.status == OK}


def read_records(paths: Iterable[Path]) -> list[EpisodeRecord]:
    records: list[EpisodeRecord] = []
    for path in paths:
        if not path.exists():
            continue
        for line in path.read_text(encoding="utf-8").splitlines():
            try:
                item = json.loads(line)
            except json.JSONDecodeError:
                continue
            if isinstance(item, dict) and "run_id" in item:
                records.append(EpisodeRecord.from_json(item))
    return records


def succeeded(records: Iterable[EpisodeRecord]) -> list[EpisodeRecord]:
    return [r for r in records if r.succeeded]


@dataclass(frozen=True)
class ChaosKill:
    """One kill of ``--chaos-every``: a line of ``chaos.jsonl``."""

    t_s: float  # since the chaos monkey started
    episode: str  # the run id, or "workers" for a shared worker
    process: str
    pid: int

    def to_json(self) -> dict[str, object]:
        return {"t_s": self.t_s, "episode": self.episode, "process": self.process, "pid": self.pid}


def append_kill(path: Path, kill: ChaosKill) -> None:
    append_text(path, json.dumps(kill.to_json()) + "\n")
