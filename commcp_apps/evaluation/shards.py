"""Splitting a bench over machines: ``eval run --shard K/N`` and ``eval merge OUT SHARD...``.

A shard is a disjoint, deterministic share of the plan: episode ``run_id`` belongs to shard
``int(sha256(run_id)[:16], 16) % N``. The share depends on the run id alone (not on the
plan's order or on which other episodes are planned), so every machine computes the same
split without talking to the others, and adding seeds or methods later does not move the
episodes already run. Each shard runs into its own results directory and writes
``shard.json`` there (its index, the count and every run id of the whole plan), so
:func:`merge` can say which planned episodes are still missing.

:func:`merge` joins shards' records into one results directory: the latest record per run
id of every shard, written in run-id order (the report does not depend on the order), the
episodes' result files and logs, and the shards' command lines. ``eval report`` on the
merged directory gives the report a single-machine run would give, apart from the wall
times and the command lines it quotes.
"""

from __future__ import annotations

import hashlib
import json
import shutil
from dataclasses import dataclass
from pathlib import Path

from commcp_apps.evaluation.plan import Episode
from commcp_apps.evaluation.records import OK, RECORDS_FILE, EpisodeRecord, RecordFile
from commcp_runtime.errors import CommCPError
from commcp_runtime.files import write_atomic

MANIFEST = "shard.json"
COPIED = ("episodes", "logs")  # per-episode files a merge brings along


@dataclass(frozen=True)
class Shard:
    """Shard ``index`` (0-based) of ``count``."""

    index: int
    count: int

    @classmethod
    def parse(cls, text: str) -> Shard:
        """``"K/N"`` with ``0 <= K < N`` (Slurm's ``$SLURM_ARRAY_TASK_ID`` with ``--array=0-(N-1)``,
        Kubernetes' ``$JOB_COMPLETION_INDEX``)."""
        index, slash, count = text.partition("/")
        try:
            shard = cls(int(index), int(count))
        except ValueError:
            raise CommCPError(f"--shard wants K/N (e.g. 0/4), got {text!r}") from None
        if not slash or shard.count < 1 or not 0 <= shard.index < shard.count:
            raise CommCPError(f"--shard K/N needs 0 <= K < N, got {text!r}")
        return shard

    def owns(self, run_id: str) -> bool:
        return shard_of(run_id, self.count) == self.index

    def select(self, plan: list[Episode]) -> list[Episode]:
        return [ep for ep in plan if self.owns(ep.run_id)]


def shard_of(run_id: str, count: int) -> int:
    return int(hashlib.sha256(run_id.encode()).hexdigest()[:16], 16) % count


def write_manifest(out: Path, shard: Shard, plan: list[Episode]) -> None:
    """``shard.json``: which share of which plan this directory holds (checked when it reruns)."""
    out.mkdir(parents=True, exist_ok=True)
    manifest = {"index": shard.index, "count": shard.count, "plan": sorted(ep.run_id for ep in plan)}
    path = out / MANIFEST
    if path.exists():
        old = _read_manifest(path)
        if (old["index"], old["count"]) != (shard.index, shard.count):
            raise CommCPError(
                f"{path}: this directory holds shard {old['index']}/{old['count']}, not "
                f"{shard.index}/{shard.count}; give each shard its own results directory"
            )
    write_atomic(path, json.dumps(manifest, indent=1) + "\n")


def _read_manifest(path: Path) -> dict[str, object]:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        raise CommCPError(f"{path}: not a shard manifest ({exc})") from None
    if not isinstance(data, dict) or not {"index", "count", "plan"} <= set(data):
        raise CommCPError(f"{path}: not a shard manifest (needs index, count, plan)")
    return data


@dataclass(frozen=True)
class MergeSummary:
    records: int
    ok: int
    shards: int
    missing: list[str]  # planned run ids with no successful record in any shard

    def line(self, out: Path) -> str:
        text = f"[bench] merged {self.shards} shards into {out}: {self.records} episodes ({self.ok} ok)"
        if self.missing:
            shown = ", ".join(self.missing[:5]) + (" ..." if len(self.missing) > 5 else "")
            text += f"; {len(self.missing)} planned episodes have no successful record yet: {shown}"
        return text


def merge(out: Path, sources: list[Path]) -> MergeSummary:
    """Join the shards' results directories into ``out`` (a new or empty directory)."""
    if not sources:
        raise CommCPError("eval merge needs at least one shard results directory")
    _check_target(out, sources)
    records = _merged_records(sources)
    planned = _planned(sources)
    out.mkdir(parents=True, exist_ok=True)
    target = RecordFile(out / RECORDS_FILE)
    for run_id in sorted(records):
        target.append(records[run_id])
    for src in sources:
        _copy_episode_files(src, out, set(records))
    _merge_commands(out, sources)
    ok = {rid for rid, rec in records.items() if rec.status == OK}
    return MergeSummary(len(records), len(ok), len(sources), sorted(planned - ok))


def _check_target(out: Path, sources: list[Path]) -> None:
    for src in sources:
        if not (src / RECORDS_FILE).is_file():
            raise CommCPError(f"{src}: no {RECORDS_FILE} (not a bench results directory)")
        if src.resolve() == out.resolve():
            raise CommCPError(f"{out}: the merge target cannot be one of the shards")
    if out.exists() and any(out.iterdir()):
        raise CommCPError(f"{out}: not empty; merge into a new directory")


def _merged_records(sources: list[Path]) -> dict[str, EpisodeRecord]:
    """The latest record per run id of each shard; a successful one beats a failure, and two
    different successful records of one run id are refused (the shards overlap)."""
    merged: dict[str, tuple[EpisodeRecord, Path]] = {}
    for src in sources:
        for run_id, rec in RecordFile(src / RECORDS_FILE).latest().items():
            seen = merged.get(run_id)
            if seen is None or (seen[0].status != OK and rec.status == OK):
                merged[run_id] = (rec, src)
            elif rec.status == OK and seen[0].status == OK and rec.result != seen[0].result:
                raise CommCPError(
                    f"{run_id} has different results in {seen[1]} and {src}: the shards overlap "
                    "(were they run with different --shard counts?)"
                )
    return {run_id: rec for run_id, (rec, _) in merged.items()}


def _planned(sources: list[Path]) -> set[str]:
    """Every run id the shards' manifests plan (checked to be one split of one plan)."""
    manifests = [_read_manifest(src / MANIFEST) for src in sources if (src / MANIFEST).is_file()]
    counts = {int(str(m["count"])) for m in manifests}
    if len(counts) > 1:
        raise CommCPError(f"the shards come from different splits (counts {sorted(counts)})")
    plans = {tuple(str(r) for r in m["plan"]) for m in manifests if isinstance(m["plan"], list)}
    if len(plans) > 1:
        raise CommCPError("the shards ran different plans (methods, scenes, seeds or overrides differ)")
    if manifests and len({int(str(m["index"])) for m in manifests}) < next(iter(counts)):
        have = sorted({int(str(m["index"])) for m in manifests})
        print(f"[bench] note: only shards {have} of {next(iter(counts))} are merged", flush=True)
    return set(next(iter(plans))) if plans else set()


def _copy_episode_files(src: Path, out: Path, run_ids: set[str]) -> None:
    for sub in COPIED:
        folder = src / sub
        if not folder.is_dir():
            continue
        (out / sub).mkdir(parents=True, exist_ok=True)
        for path in sorted(folder.iterdir()):
            if path.stem in run_ids and not (out / sub / path.name).exists():
                shutil.copy2(path, out / sub / path.name)


def _merge_commands(out: Path, sources: list[Path]) -> None:
    lines: list[str] = []
    for src in sources:
        path = src / "commands.txt"
        if path.is_file():
            lines += path.read_text(encoding="utf-8").splitlines()
    if lines:
        write_atomic(out / "commands.txt", "\n".join(dict.fromkeys(lines)) + "\n")
