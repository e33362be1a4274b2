"""The calibration command's report lines and its coverage check."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from agents.conformal import Thresholds
from commcp_apps.calibrate import report
from commcp_apps.calibration_check import Labelled, check, mean_set_size

TH = Thresholds(a=0.7, b=0.4, eps1_a=0.4, eps1_b=0.18, n_a=30, n_b=31, model="m", backend="b")


def rows(hit_rates: list[float], option: str = "A", per_scene: int = 20) -> list[Labelled]:
    """Pairs of one option, scene k covering a share ``hit_rates[k]`` of its pairs."""
    out = []
    for k, rate in enumerate(hit_rates):
        hits = round(rate * per_scene)
        for i in range(per_scene):
            p = 0.9 if i < hits else 0.1  # TH keeps A at >= 0.7, B at >= 0.4
            out.append(Labelled(f"s{k}", option, {option: p}))
    return out


def test_the_calibration_line_names_each_options_miscoverage() -> None:
    line = report(TH)
    assert "threshold A 0.7000 (eps1_a 0.4, n=30)" in line and "threshold B 0.4000 (eps1_b 0.18, n=31)" in line


def test_the_check_reports_each_options_coverage_against_its_own_target() -> None:
    a, b = check(TH, rows([0.6, 0.7, 0.8]) + rows([0.9, 0.8], "B"))
    assert (a.coverage, a.n, a.scenes, a.target) == (0.7, 60, 3, 0.6)
    assert math.isclose(b.coverage, 0.85) and b.target == 0.82 and b.scenes == 2
    assert a.low <= a.coverage <= a.high and b.low <= b.coverage <= b.high
    assert "A: coverage 0.700" in a.line() and "n=60 pairs in 3 scenes" in a.line() and a.line().endswith("meets")
    assert check(TH, rows([0.5]))[0].line().endswith("below")


def test_the_interval_resamples_scenes_not_pairs() -> None:
    # Scenes all alike: no between-scene spread, the interval collapses to the point.
    same = check(TH, rows([0.7] * 10))[0]
    assert same.low == same.high == 0.7
    # Scenes that differ: the same pooled coverage, a wide interval (a pair bootstrap
    # would be about +-0.03 over these 200 pairs).
    mixed = check(TH, rows([0.2, 1.0] * 5))[0]
    assert mixed.coverage == 0.6 and mixed.high - mixed.low > 0.3


def test_the_check_is_reproducible_and_handles_a_missing_option() -> None:
    data = rows([0.2, 0.5, 0.9, 0.7])
    assert check(TH, data, seed=3)[0] == check(TH, data, seed=3)[0]
    b = check(TH, data)[1]
    assert b.n == 0 and math.isnan(b.coverage)
    assert mean_set_size(TH, data) == np.mean([r.probabilities["A"] >= 0.7 for r in data])


def commcp(*argv: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "commcp_apps", *argv], cwd=cwd, capture_output=True, text=True, timeout=240
    )


@pytest.mark.slow
def test_thresholds_fitted_on_one_seed_are_checked_on_another(tmp_path: Path) -> None:
    """The oracle calibrated on 3 scenes of one generator seed, checked on 3 of another."""
    for seed, name in ((2024, "fit"), (7, "fresh")):
        done = commcp("dataset", "generate", "--seed", str(seed), "--test-scenes", "0", "--calibration-scenes", "3",
                      "--out", str(tmp_path / name), cwd=tmp_path)  # fmt: skip
        assert done.returncode == 0, done.stderr
    th = tmp_path / "th.json"
    llm = ("--models.llm.name=oracle", "--models.llm.backend=oracle", f"--conformal.thresholds={th}")
    done = commcp("calibrate", "--data", str(tmp_path / "fit"), *llm, "--out", str(th), cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    fitted = Thresholds.load(th)
    assert fitted.n_a > 10 and fitted.temperature == 0.7
    fresh = commcp("calibrate", "--check", "--data", str(tmp_path / "fresh"), *llm, cwd=tmp_path)
    assert fresh.returncode == 0, fresh.stderr
    lines = [ln for ln in fresh.stdout.splitlines() if "scene-bootstrap interval" in ln]
    assert [ln[:2] for ln in lines] == ["A:", "B:"] and all("in 3 scenes" in ln for ln in lines)
    assert "in-sample" not in fresh.stderr
    same = commcp("calibrate", "--check", "--data", str(tmp_path / "fit"), *llm, cwd=tmp_path)
    assert same.returncode == 0 and "in-sample" in same.stderr
