"""``commcp eval run --sweep llm`` and its report, on hand-made scene files and records (no episodes run)."""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from commcp_apps.cli import build_parser
from commcp_apps.evaluation import cli as bench_cli
from commcp_apps.evaluation import plots
from commcp_apps.evaluation.plan import Episode, PlanSpec, build_plan, run_suffix
from commcp_apps.evaluation.records import EpisodeRecord, Provenance, RecordFile
from commcp_apps.evaluation.sweep import LLM_LEVELS, Level, run_levels, sweep_levels
from commcp_apps.evaluation.sweep_report import is_sweep, load_level, write_sweep_report
from commcp_runtime.errors import CommCPError
from tests.conftest import ROOT

from .test_metrics import rec

LEVELS = ["oracle-llm-weak", "oracle", "oracle-llm-strong", "oracle-llm-overconfident"]


def fake_split(tmp_path: Path, scenes: int = 2) -> Path:
    split = tmp_path / "data" / "test"
    split.mkdir(parents=True)
    for i in range(scenes):
        (split / f"scene_00{i}.json").write_text("{}")
        (split / f"scene_00{i}.questions.json").write_text("{}")
    return tmp_path / "data"


def bench_args(*argv: str) -> Any:
    args, rest = build_parser().parse_known_args(["eval", "run", *argv])
    return args, [a[2:] for a in rest]


def test_levels_set_the_profile_per_level_and_their_own_directories(tmp_path: Path) -> None:
    levels = sweep_levels("llm", tmp_path / "res", ["time.message_rate=2", "conformal.thresholds=th/{level}.json"])
    assert list(LLM_LEVELS) == LEVELS and [lv.name for lv in levels] == LEVELS
    assert [lv.results_dir for lv in levels] == [tmp_path / "res" / name for name in LEVELS]
    for lv in levels:
        assert lv.overrides == (
            "time.message_rate=2",
            f"conformal.thresholds=th/{lv.name}.json",
            f"models.llm.name={lv.name}",
        )
    split = fake_split(tmp_path) / "test"
    plans = [build_plan(PlanSpec(("commcp", "no-cp"), split, 2, 1, None, lv.overrides)) for lv in levels]
    for lv, plan in zip(levels, plans, strict=True):
        assert len(plan) == 4
        cfg = plan[0].config(Path("x.json"))
        assert cfg.models.llm.name == lv.name and cfg.models.llm.backend == "oracle"
        assert cfg.conformal.thresholds == f"th/{lv.name}.json" and cfg.time.message_rate == 2.0
    run_ids = [ep.run_id for plan in plans for ep in plan]
    assert len(set(run_ids)) == len(run_ids)  # the levels never share a run id
    with pytest.raises(CommCPError, match="per level"):
        sweep_levels("llm", tmp_path, ["models.llm.name=oracle"])
    with pytest.raises(CommCPError, match="unknown sweep"):
        sweep_levels("vlm", tmp_path, [])


def write_thresholds(directory: Path, names: list[str]) -> None:
    directory.mkdir(parents=True, exist_ok=True)
    for name in names:
        (directory / f"{name}.json").write_text(json.dumps({"a": 0.5, "b": 0.6, "eps1": 0.2, "model": name}))


def test_sweep_checks_then_runs_each_level_in_order(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    data = fake_split(tmp_path)
    write_thresholds(tmp_path / "th", LEVELS)
    ran: list[tuple[Path, list[str], list[Episode]]] = []

    def fake_run(plan: list[Episode], out: Path, _args: Any, overrides: list[str], _prefork: Any) -> int:
        ran.append((out, overrides, plan))
        return 1 if out.name == "oracle" else 0  # a level with a failed episode does not stop the sweep

    monkeypatch.setattr(bench_cli, "run_plan", fake_run)
    args, overrides = bench_args(
        str(tmp_path / "res"),
        "--sweep",
        "llm",
        "--scenes",
        "1",
        "--seeds",
        "2",
        "--data",
        str(data),
        f"--conformal.thresholds={tmp_path}/th/{{level}}.json",
    )
    assert bench_cli.run_main(args, overrides) == 1
    assert [r[0] for r in ran] == [tmp_path / "res" / name for name in LEVELS]
    for (_, level_overrides, plan), name in zip(ran, LEVELS, strict=True):
        assert level_overrides[-1] == f"models.llm.name={name}"
        assert sorted({ep.method for ep in plan}) == ["com-control", "commcp", "no-cp"]  # the sweep's default
        assert len(plan) == 6  # 3 methods x 1 scene x 2 seeds
    out = capsys.readouterr().out
    starts = [line for line in out.splitlines() if "sweep level" in line]
    assert starts == [f"[bench] sweep level {i}/4 starts: {n} (models.llm.name={n})" for i, n in enumerate(LEVELS, 1)]


def test_an_interrupted_level_stops_the_sweep() -> None:
    levels = [Level(n, Path(n), (f"models.llm.name={n}",)) for n in LEVELS]
    seen: list[str] = []

    def run(level: Level, _plan: list[Episode]) -> int:
        seen.append(level.name)
        return 130 if level.name == "oracle" else 0

    assert run_levels(levels, [[] for _ in levels], run) == 130
    assert seen == ["oracle-llm-weak", "oracle"]


def eval_run(*args: str) -> subprocess.CompletedProcess[str]:
    """``commcp eval run ARGS`` as a child process (its exit code and output)."""
    argv = [sys.executable, "-m", "commcp_apps", "eval", "run", *args]
    return subprocess.run(argv, cwd=ROOT, capture_output=True, text=True, timeout=120)


def test_missing_thresholds_fail_early_naming_the_calibrate_command(tmp_path: Path) -> None:
    write_thresholds(tmp_path / "th", ["oracle", "oracle-llm-weak"])
    res = tmp_path / "res"
    # --seeds 0: the thresholds check comes first; without it the plan's checks would fail instead
    # (before any benchmark generation or episode could start).
    proc = eval_run(
        str(res),
        "--sweep",
        "llm",
        "--seeds",
        "0",
        "--data",
        str(tmp_path / "nodata"),
        f"--conformal.thresholds={tmp_path}/th/{{level}}.json",
    )
    assert proc.returncode == 2, proc.stdout + proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "2 level(s) have no conformal thresholds file" in lines[0], proc.stderr
    for name in ("oracle-llm-strong", "oracle-llm-overconfident"):
        assert (
            f"commcp calibrate --data {tmp_path / 'nodata'} --models.llm.name={name} --out {tmp_path}/th/{name}.json"
        ) in lines[0]
    assert "name=oracle-llm-weak " not in lines[0] and "name=oracle " not in lines[0]
    assert not res.exists()  # nothing started, no benchmark generated
    no_cp = eval_run(
        str(res),
        "--sweep",
        "llm",
        "--methods",
        "no-cp,mmfbe",
        "--data",
        str(tmp_path / "nodata"),
        "--models.llm.name=x",
    )
    assert no_cp.returncode == 2 and "sets models.llm.name per level" in no_cp.stderr, no_cp.stderr


def test_a_finished_sweep_resumes_without_running_anything(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data = fake_split(tmp_path, scenes=1)
    res = tmp_path / "res"
    args, overrides = bench_args(str(res), "--sweep", "llm", "--methods", "no-cp", "--seeds", "1", "--data", str(data))
    for lv in sweep_levels("llm", res, overrides):
        for ep in build_plan(PlanSpec(("no-cp",), data / "test", 2, 1, None, lv.overrides)):
            RecordFile(lv.results_dir / "episodes.jsonl").append(EpisodeRecord(ep.run_id, "ok"))
    assert bench_cli.run_main(args, overrides) == 0
    captured = capsys.readouterr()
    assert captured.err.count("[bench] 1/1 done, 0 failed") == 4, captured.err
    assert (res / "commands.txt").exists()
    assert all(len((res / n / "episodes.jsonl").read_text().splitlines()) == 1 for n in LEVELS)


# (level, method, scene, seed) -> (NTC, final SR); see the expected differences below.
_SR = {1.0: [(10.0, True), (20.0, True)], 0.5: [(10.0, True), (20.0, False)], 0.0: [(10.0, False), (20.0, False)]}
EPISODES = {
    ("oracle-llm-weak", "commcp"): {("a", 0): (0.30, 1.0), ("a", 1): (0.40, 0.5), ("b", 0): (0.50, 0.5)},
    ("oracle-llm-weak", "no-cp"): {
        ("a", 0): (0.40, 0.5),
        ("a", 1): (0.45, 0.5),
        ("b", 0): (0.70, 0.0),
        ("b", 1): (0.90, 0.0),
    },  # (b, 1): no other method ran it
    ("oracle-llm-weak", "com-control"): {("a", 0): (0.35, 1.0), ("a", 1): (0.60, 0.0), ("b", 0): (0.55, 0.5)},
    ("oracle", "commcp"): {("a", 0): (0.2, 1.0), ("a", 1): (0.6, 1.0), ("b", 0): (0.1, 1.0)},
    ("oracle", "no-cp"): {("a", 0): (0.3, 1.0), ("a", 1): (0.3, 0.5), ("b", 0): (0.9, 1.0)},
    ("oracle", "com-control"): {("a", 0): (0.4, 0.5), ("a", 1): (0.9, 1.0)},  # (b, 0) missing: 2 pairs
    ("oracle-llm-strong", "commcp"): {("a", 0): (0.2, 1.0)},
}


def sweep_records(root: Path, thresholds: Path, thresholds_sha: str) -> None:
    for (level, method), episodes in EPISODES.items():
        suffix = run_suffix(2, (f"models.llm.name={level}",))
        for (scene, seed), (ntc, sr) in episodes.items():
            # commcp names the scene by another path: pairing goes by the file's hash
            path = f"/abs/data/test/scene_{scene}.json" if method == "commcp" else f"data/test/scene_{scene}.json"
            prov = Provenance(
                scene_sha256=f"sha-{scene}",
                llm=f"oracle:{level}",
                vlm="oracle:oracle",
                thresholds=str(thresholds) if level == "oracle-llm-weak" else "",
                git="abc",
                thresholds_sha256=thresholds_sha,
            )
            r = rec(
                method, path, seed, _SR[sr], ntc=ntc, provenance=prov, backend=f"llm=oracle:{level} vlm=oracle:oracle"
            )
            r = dataclasses.replace(r, run_id=f"b-{method}-scene{scene}-s{seed}{suffix}")
            RecordFile(root / level / "episodes.jsonl").append(r)
    RecordFile(root / "oracle-llm-strong" / "episodes.jsonl").append(
        EpisodeRecord("b-no-cp-scenea-s0", "failed", error="timed out")
    )


@pytest.fixture
def swept(tmp_path: Path) -> Path:
    """A sweep directory of :data:`EPISODES`, the weak level with its (unchanged) thresholds file."""
    from commcp_apps.evaluation.records import file_sha256

    th = tmp_path / "th.json"
    th.write_text(
        json.dumps(
            {"a": 0.15, "b": 0.2366, "eps1_a": 0.4, "eps1_b": 0.18, "model": "oracle-llm-weak", "n_a": 7, "n_b": 8}
        )
    )
    res = tmp_path / "res"
    sweep_records(res, th, file_sha256(str(th)))
    return res


def test_sweep_levels_pair_by_scene_and_seed(swept: Path) -> None:
    assert is_sweep(swept) and not is_sweep(swept / "oracle")
    weak = load_level(swept / "oracle-llm-weak")
    ntc = weak.diff("commcp", "no-cp", lambda r: r.summary.ntc)
    assert ntc.n == 3 and ntc.mean == pytest.approx(-0.116667, abs=1e-6) and ntc.se == pytest.approx(0.044096, abs=1e-6)
    oracle = load_level(swept / "oracle")
    ntc = oracle.diff("commcp", "no-cp", lambda r: r.summary.ntc)
    assert ntc.n == 2 and ntc.mean == pytest.approx(0.1) and ntc.se == pytest.approx(0.2)  # on the pairs all 3 ran


def test_sweep_report_tables_and_figure(swept: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    calls: list[tuple[Any, ...]] = []
    real = plots.paired_levels

    def recorded(*a: Any) -> Path:
        calls.append(a)
        return real(*a)

    monkeypatch.setattr(plots, "paired_levels", recorded)
    report = write_sweep_report(swept, level_reports=False).read_text()
    rows = {line.split(" | ")[0]: line for line in report.splitlines() if line.startswith("| oracle")}
    # SR@0.4 equals the final SR here (every answer comes by 0.2 T_max)
    assert rows["| oracle-llm-weak"] == (
        "| oracle-llm-weak | +0.333 ± 0.167 (n=3) | +0.167 ± 0.167 (n=3) | "
        "-0.117 ± 0.044 (n=3) | -0.100 ± 0.050 (n=3) | "
        "+0.333 ± 0.167 (n=3) | +0.167 ± 0.167 (n=3) |"
    )
    assert rows["| oracle"] == (
        "| oracle | +0.250 ± 0.250 (n=2) | +0.250 ± 0.250 (n=2) | "
        "+0.100 ± 0.200 (n=2) | -0.250 ± 0.050 (n=2) | "
        "+0.250 ± 0.250 (n=2) | +0.250 ± 0.250 (n=2) |"
    )
    assert rows["| oracle-llm-strong"] == "| oracle-llm-strong | – | – | – | – | – | – |"
    assert "| no-cp | 3 | 0.33 | 0.33 | 0.33 |" in report  # (b, 1) left out of the weak level's table
    assert "a = 0.150, b = 0.237, ε₁ = 0.4 (A) / 0.18 (B), calibrated on 7 + 8 pairs" in report
    assert "1 failed" in report and "signal 1.5, relevance bias 1.2" in report
    assert (swept / "sweep.png").read_bytes()[:4] == b"\x89PNG"
    [(levels, panels, _title, backend, _path)] = calls
    assert levels == ["oracle-llm-weak", "oracle", "oracle-llm-strong"]  # sweep order, not directory order
    assert "oracle" in backend and "vlm=oracle:oracle" in backend
    ntc_panel = panels[1][1]
    assert ntc_panel["CommCP − No-CP"][:2] == [  # (mean, 95 % t-interval half-width: SE 0.044096 x t95(3))
        pytest.approx((-0.116667, 0.044096 * 4.302653), abs=1e-6),
        pytest.approx((0.1, 0.2 * 12.706205)),  # SE 0.2 over 2 pairs
    ]
    assert all(math.isnan(x) for x in ntc_panel["CommCP − No-CP"][2])  # one level without pairs
