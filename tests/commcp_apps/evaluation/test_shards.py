"""``eval run --shard K/N`` and ``eval merge``: disjoint shares, a merge that loses nothing."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from commcp_apps.evaluation.plan import Episode
from commcp_apps.evaluation.records import OK, RECORDS_FILE, EpisodeRecord, RecordFile
from commcp_apps.evaluation.shards import MANIFEST, Shard, merge, write_manifest
from commcp_runtime.errors import CommCPError
from tests.commcp_apps.evaluation.test_bench import bench
from tests.conftest import Children

# What sharding and merging are checked for does not need a benchmark episode's whole T_max
# (about 1,200 s: 20 to 60 s of wall time an episode); the override is part of every run id.
T_MAX = "--time.t_max=120"


def _plan(n: int) -> list[Episode]:
    return [Episode(f"b-m{i % 3}-scene{i:03d}-s0", f"m{i % 3}", Path(f"s{i}.json"), 0, ()) for i in range(n)]


def test_shards_are_disjoint_cover_the_plan_and_do_not_move_when_the_plan_grows() -> None:
    plan = _plan(60)
    shares = [Shard(k, 4).select(plan) for k in range(4)]
    ids = [ep.run_id for share in shares for ep in share]
    assert sorted(ids) == sorted(ep.run_id for ep in plan) and len(set(ids)) == len(ids)
    assert all(len(share) >= 5 for share in shares)  # no shard left (nearly) idle by the hash
    bigger = _plan(90)
    for k in range(4):
        again = {ep.run_id for ep in Shard(k, 4).select(bigger)}
        assert {ep.run_id for ep in shares[k]} <= again


@pytest.mark.parametrize("text", ["2/2", "-1/3", "a/3", "1", "0/0"])
def test_bad_shard_specs_are_refused_with_the_rule(text: str) -> None:
    with pytest.raises(CommCPError, match="K/N"):
        Shard.parse(text)


def _record(run_id: str, status: str = OK, value: float = 0.5) -> EpisodeRecord:
    return EpisodeRecord(run_id, status, result={"sr": value} if status == OK else None)


def _shard_dir(root: Path, shard: Shard, plan: list[Episode], records: list[EpisodeRecord]) -> Path:
    out = root / f"shard{shard.index}"
    write_manifest(out, shard, plan)
    for rec in records:
        RecordFile(out / RECORDS_FILE).append(rec)
        (out / "episodes").mkdir(exist_ok=True)
        (out / "episodes" / f"{rec.run_id}.json").write_text("{}")
    (out / "commands.txt").write_text(f"commcp eval run {out} --shard {shard.index}/{shard.count}\n")
    return out


def test_merge_joins_every_record_and_names_what_is_missing(tmp_path: Path) -> None:
    plan = _plan(12)
    dirs = []
    for k in range(2):
        mine = [ep.run_id for ep in Shard(k, 2).select(plan)]
        done = [_record(r) for r in mine[1:]] + [_record(mine[0], "failed")]  # each shard has one failure
        dirs.append(_shard_dir(tmp_path, Shard(k, 2), plan, done))
    summary = merge(tmp_path / "all", dirs)
    records = RecordFile(tmp_path / "all" / RECORDS_FILE).latest()
    assert sorted(records) == sorted(ep.run_id for ep in plan)
    assert summary.records == 12 and summary.ok == 10 and len(summary.missing) == 2
    lines = (tmp_path / "all" / RECORDS_FILE).read_text().splitlines()
    assert [json.loads(x)["run_id"] for x in lines] == sorted(records)  # run-id order
    assert len(list((tmp_path / "all" / "episodes").iterdir())) == 12
    assert len((tmp_path / "all" / "commands.txt").read_text().splitlines()) == 2


def test_merge_refuses_overlapping_shards_and_a_non_empty_target(tmp_path: Path) -> None:
    plan = _plan(4)
    a = _shard_dir(tmp_path, Shard(0, 2), plan, [_record(plan[0].run_id, value=0.5)])
    b = _shard_dir(tmp_path, Shard(1, 2), plan, [_record(plan[0].run_id, value=1.0)])
    with pytest.raises(CommCPError, match="overlap"):
        merge(tmp_path / "all", [a, b])
    with pytest.raises(CommCPError, match="not empty"):
        merge(a, [b])
    with pytest.raises(CommCPError, match=r"no episodes\.jsonl"):
        merge(tmp_path / "x", [tmp_path / "nothing"])


def test_a_directory_holds_one_shard(tmp_path: Path) -> None:
    write_manifest(tmp_path, Shard(0, 2), _plan(4))
    with pytest.raises(CommCPError, match="holds shard 0/2"):
        write_manifest(tmp_path, Shard(1, 2), _plan(4))
    assert json.loads((tmp_path / MANIFEST).read_text())["count"] == 2


def _comparable(report: str, *dirs: Path) -> str:
    """The report less what differs between any two runs: wall times, paths, command lines."""
    body = report.split("## Commands")[0]
    body = re.sub(r"Per-episode wall time.*\n", "", body)
    for d in dirs:
        body = body.replace(str(d), "RESULTS")
    return body


@pytest.mark.slow
@pytest.mark.timeout(1800)
def test_two_merged_shards_report_what_one_unsharded_run_reports(
    tmp_path: Path, children: Children, benchmark_data: Path
) -> None:
    data = benchmark_data
    common = ["--quick", "--scenes", "2", "--methods", "mmfbe,mmeuc", "--data", str(data), "--timeout", "900", T_MAX]
    whole = tmp_path / "whole"
    bench(children, "run", str(whole), *common)
    shards = [tmp_path / f"shard{k}" for k in range(2)]
    for k, out in enumerate(shards):
        text = bench(children, "run", str(out), *common, "--shard", f"{k}/2")
        assert f"shard {k}/2:" in text
    merged = tmp_path / "merged"
    assert "4 episodes (4 ok)" in bench(children, "merge", str(merged), *map(str, shards))
    reports = []
    for out in (whole, merged):
        bench(children, "report", str(out), "--data", str(data))
        reports.append(_comparable((out / "report.md").read_text(), out))
    assert reports[0] == reports[1]
    assert "| mmfbe | 2 |" in reports[1]


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_a_shard_uses_workers_someone_else_runs(
    tmp_path: Path, children: Children, endpoint: str, benchmark_data: Path
) -> None:
    """``--worker-connect ENDPOINT``: the bench starts no worker and its episodes use the given one."""
    data = benchmark_data
    worker = children.start("-m", "commcp_apps", "worker", "--role", "vlm", "--listen", endpoint)
    out = tmp_path / "shard"
    args = ["--scenes", "1", "--seeds", "1", "--methods", "mmfbe", "--data", str(data), "--timeout", "600", T_MAX]
    text = bench(children, "run", str(out), *args, "--worker-connect", endpoint, "--shard", "0/1")
    assert f"using the inference workers at {endpoint}" in text
    [record] = RecordFile(out / RECORDS_FILE).latest().values()
    assert record.succeeded, record.error
    assert not (out / "logs" / "workers.log").exists()  # none started here
    assert worker.poll() is None  # and the bench left the outside worker running
