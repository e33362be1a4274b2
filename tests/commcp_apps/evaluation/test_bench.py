"""``commcp eval run --quick`` end to end on one scene and two methods, then ``eval report``."""

from __future__ import annotations

import json
import subprocess
import sys
import uuid
from pathlib import Path
from typing import Any

import pytest

from commcp_apps.evaluation.plan import run_suffix
from tests.conftest import ROOT, Children


def bench(children: Children, *args: str, timeout: float = 1000) -> str:
    proc = children.start("-m", "commcp_apps", "eval", *args, env={"RERUN": "off"})
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        pytest.fail(f"commcp eval {' '.join(args)} did not finish in {timeout} s")
    text = out.decode(errors="replace") + err.decode(errors="replace")
    assert proc.returncode == 0, text[-4000:]
    return text


# What the quick bench test checks (records, provenance, fork against exec, resume, the report)
# does not need a benchmark episode's whole T_max (about 1,200 s: up to 60 s of wall time); the
# override is part of the run ids (``-x`` and its hash).
T_MAX = "time.t_max=120"
SUFFIX = run_suffix(2, (T_MAX,))


def quick_args(results: Path, data: Path, methods: str, jobs: int, *extra: str) -> list[str]:
    """``eval run`` of the quick preset on one scene, its episodes cut at T_MAX. The
    per-episode wall-clock limit is generous: a CommCP episode took about 60 s alone, but
    over 240 s beside other work on 2 cores (it failed so once), and the limit is a safety
    net, not what is tested."""
    limits = ["--jobs", str(jobs), "--data", str(data), "--timeout", "900", f"--{T_MAX}"]
    return ["run", str(results), "--quick", "--scenes", "1", "--methods", methods, *limits, *extra]


def _check_records(results: Path, records: list[dict[str, Any]]) -> None:
    """Both episodes finished, each with its method, provenance and log."""
    assert sorted(r["run_id"] for r in records) == [f"b-commcp-scene000-s0{SUFFIX}", f"b-mmfbe-scene000-s0{SUFFIX}"]
    for r in records:
        assert r["status"] == "ok", r["error"]
        assert r["result"]["method"] == r["config"]["agent"]["method"]
        assert r["provenance"]["thresholds_sha256"] and r["provenance"]["commcp_runtime"]
        assert r["provenance"]["llm"] == "oracle:oracle"
        assert (results / "logs" / f"{r['run_id']}.log").stat().st_size > 0


@pytest.mark.slow
@pytest.mark.timeout(2400)  # three benches and a report on 2 shared cores
def test_quick_bench_runs_resumes_and_reports(tmp_path: Path, children: Children, benchmark_data: Path) -> None:
    data = benchmark_data
    results = tmp_path / "results"
    args = quick_args(results, data, "commcp,mmfbe", 2)
    bench(children, *args)
    lines = (results / "episodes.jsonl").read_text().splitlines()
    records = [json.loads(line) for line in lines]
    _check_records(results, records)
    fresh = tmp_path / "fresh"
    bench(children, *quick_args(fresh, data, "commcp", 1, "--fresh-processes"))
    [exec_record] = [json.loads(line) for line in (fresh / "episodes.jsonl").read_text().splitlines()]
    [fork_record] = [r for r in records if r["run_id"] == f"b-commcp-scene000-s0{SUFFIX}"]
    assert _outcome(exec_record) == _outcome(fork_record)  # forked or exec'd: the same episode
    again = bench(children, *args)
    assert "2/2 done" in again
    assert len((results / "episodes.jsonl").read_text().splitlines()) == len(lines)  # nothing ran again
    bench(children, "report", str(results), "--data", str(data))
    report = (results / "report.md").read_text()
    assert "| commcp | 1 |" in report and "oracle-tour" in report and "llm=oracle:oracle" in report
    for png in ("sr_vs_ntc.png", "sr_vs_ntc_by_size.png", "size_advantage.png"):
        assert (results / png).read_bytes()[:4] == b"\x89PNG"


def _outcome(record: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in record["result"].items() if k != "wall_time_s"}


def test_bench_rejects_per_episode_overrides(tmp_path: Path) -> None:
    for bad in ("--agent.method=mmfbe", "--seed=1"):
        proc = subprocess.run(
            [sys.executable, "-m", "commcp_apps", "eval", "run", str(tmp_path), bad],
            cwd=ROOT,
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert proc.returncode == 2 and "per episode" in proc.stderr, proc.stderr


@pytest.mark.slow
def test_episode_timeout_kills_the_episode_and_records_the_failure(
    tmp_path: Path, children: Children, benchmark_data: Path
) -> None:
    data = benchmark_data
    results = tmp_path / "results"
    mark = f"bench-timeout-{uuid.uuid4().hex}"
    proc = children.start(
        "-m",
        "commcp_apps",
        "eval",
        "run",
        str(results),
        "--scenes",
        "1",
        "--seeds",
        "1",
        "--methods",
        "mmfbe",
        "--data",
        str(data),
        "--timeout",
        "3",
        env={"RERUN": "off", "COMMCP_TEST_MARK": mark},
    )
    out, err = proc.communicate(timeout=300)
    assert proc.returncode == 1, (out + err).decode(errors="replace")[-3000:]
    [record] = [json.loads(line) for line in (results / "episodes.jsonl").read_text().splitlines()]
    assert record["status"] == "failed" and "timed out" in record["error"]
    log = (results / "logs" / f"{record['run_id']}.log").read_text()
    assert "state dump (SIGUSR1)" in log  # where the survivors waited, before they were stopped
    assert not _marked_processes(mark)  # the episode's processes (forked ones included) are gone


def _marked_processes(mark: str) -> list[int]:
    """Processes whose environment carries ``COMMCP_TEST_MARK=mark`` (forked children inherit it too)."""
    found = []
    needle = f"COMMCP_TEST_MARK={mark}".encode()
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                if needle in (entry / "environ").read_bytes():
                    found.append(int(entry.name))
            except OSError:
                continue
    return found
