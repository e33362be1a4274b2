from __future__ import annotations

import json
import logging
import math
from pathlib import Path

import numpy as np
import pytest

from agents.conformal import (
    Thresholds,
    calibrate,
    conformal_quantile,
    coverage,
    probability_threshold,
)
from agents.methods import METHODS
from agents.threshold_files import load_thresholds
from commcp_runtime.config import AgentConfig, ConformalConfig, RunConfig
from commcp_runtime.errors import CommCPError


def test_quantile_matches_the_finite_sample_formula() -> None:
    scores = [0.1 * i for i in range(1, 10)]  # n = 9
    # eps = 0.2: ceil(10 * 0.8) = 8 -> 8th smallest = 0.8
    assert conformal_quantile(scores, 0.2) == pytest.approx(0.8)
    # eps = 0.5: ceil(10 * 0.5) = 5 -> 0.5
    assert conformal_quantile(scores, 0.5) == pytest.approx(0.5)
    # eps = 0.05: ceil(10 * 0.95) = 10 > n -> keep everything
    assert math.isinf(conformal_quantile(scores, 0.05))


def test_threshold_is_one_minus_quantile_of_one_minus_p() -> None:
    probs = [0.95, 0.9, 0.8, 0.7, 0.6, 0.5, 0.4, 0.3, 0.2]
    # scores 0.05..0.8 sorted: 0.05,0.1,0.2,0.3,0.4,0.5,0.6,0.7,0.8; eps=0.2 -> rank 8 -> 0.7
    assert probability_threshold(probs, 0.2) == pytest.approx(0.3)


def test_coverage_holds_on_exchangeable_data() -> None:
    rng = np.random.default_rng(0)
    cal_a, cal_b = rng.beta(5, 2, 500), rng.beta(2, 2, 500)
    th = calibrate(list(cal_a), list(cal_b), eps1_a=0.1, eps1_b=0.1, model="m", backend="b")
    test = [("A", {"A": float(p), "B": 0.0}) for p in rng.beta(5, 2, 2000)]
    test += [("B", {"A": 0.0, "B": float(p)}) for p in rng.beta(2, 2, 2000)]
    report = coverage(th, test)
    assert report.coverage_a >= 0.9 - 0.02 and report.coverage_b >= 0.9 - 0.02
    assert 0.0 < report.mean_set_size <= 2.0


def test_each_option_is_calibrated_at_its_own_miscoverage() -> None:
    rng = np.random.default_rng(1)
    probs = list(rng.beta(3, 2, 2000))  # the same scores for both options
    th = calibrate(probs, probs, eps1_a=0.4, eps1_b=0.18, model="m", backend="b")
    assert (th.eps1_a, th.eps1_b) == (0.4, 0.18)
    assert th.a == probability_threshold(probs, 0.4) and th.b == probability_threshold(probs, 0.18)
    assert th.a > th.b  # less coverage asked of A: a stricter threshold
    test = [(o, {o: float(p)}) for o in ("A", "B") for p in rng.beta(3, 2, 4000)]
    report = coverage(th, test)
    assert report.coverage_a == pytest.approx(0.6, abs=0.05)
    assert report.coverage_b == pytest.approx(0.82, abs=0.05)


def test_thresholds_file_round_trip_and_errors(tmp_path: Path) -> None:
    th = Thresholds(a=0.6, b=0.8, eps1_a=0.4, eps1_b=0.18, n_a=10, n_b=12, model="oracle", backend="oracle")
    path = th.save(tmp_path / "t.json")
    assert Thresholds.load(path) == th
    assert th.keeps("A", 0.6) and not th.keeps("A", 0.59) and not th.keeps("C", 1.0)
    (tmp_path / "bad.json").write_text('{"format": "other"}')
    with pytest.raises(CommCPError, match="not a"):
        Thresholds.load(tmp_path / "bad.json")
    with pytest.raises(CommCPError, match="no such thresholds file"):
        Thresholds.load(tmp_path / "missing.json")
    (tmp_path / "eps.json").write_text(path.read_text().replace('"eps1_b": 0.18', '"eps1_b": 1.5'))
    with pytest.raises(CommCPError, match="eps1_a and eps1_b"):
        Thresholds.load(tmp_path / "eps.json")


def test_an_old_single_eps1_file_asks_for_recalibration(tmp_path: Path) -> None:
    old = {
        "format": "commcp.Thresholds/1",
        "a": 0.6,
        "b": 0.8,
        "eps1": 0.2,
        "n_a": 10,
        "n_b": 10,
        "model": "oracle",
        "backend": "oracle",
        "command": "commcp calibrate --data data/mmeqa",
        "pairs_hash": "",
    }
    (tmp_path / "old.json").write_text(json.dumps(old))
    with pytest.raises(CommCPError) as info:
        Thresholds.load(tmp_path / "old.json")
    message = str(info.value)
    assert "\n" not in message and "commcp.Thresholds/1" in message
    assert "re-run `commcp calibrate`" in message and "commcp calibrate --data data/mmeqa" in message


def test_shipped_thresholds_files_load_and_record_their_calibration() -> None:
    files = sorted((Path(__file__).resolve().parents[2] / "agents" / "thresholds").glob("*.json"))
    assert files
    for f in files:
        th = Thresholds.load(f)
        assert 0.0 < th.eps1_a < 1.0 and 0.0 < th.eps1_b < 1.0 and th.command.startswith("commcp calibrate")


def test_a_file_records_its_temperature_and_one_without_reads_as_1(tmp_path: Path) -> None:
    th = calibrate([0.9] * 10, [0.8] * 10, 0.4, 0.18, "oracle", "oracle", temperature=0.7)
    path = th.save(tmp_path / "t.json")
    assert Thresholds.load(path).temperature == 0.7
    data = json.loads(path.read_text())
    del data["temperature"]
    (tmp_path / "old.json").write_text(json.dumps(data))
    assert Thresholds.load(tmp_path / "old.json").temperature == 1.0


def test_an_agent_warns_of_thresholds_made_at_another_temperature(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    path = calibrate([0.9] * 10, [0.8] * 10, 0.4, 0.18, "oracle", "oracle", temperature=1.0).save(tmp_path / "t.json")
    cfg = RunConfig(conformal=ConformalConfig(thresholds=str(path)))
    with caplog.at_level(logging.WARNING, logger="agent"):
        load_thresholds(cfg, METHODS["commcp"])
    assert "temperature 1; the LLM's is 0.7" in caplog.text
    caplog.clear()
    cfg.agent.llm_temperature = 1.0
    with caplog.at_level(logging.WARNING, logger="agent"):
        load_thresholds(cfg, METHODS["commcp"])
    assert "temperature" not in caplog.text


def test_the_shipped_oracle_files_are_calibrated_at_the_default_temperature() -> None:
    folder = Path(__file__).resolve().parents[2] / "agents" / "thresholds"
    for f in sorted(folder.glob("oracle*.json")):
        assert Thresholds.load(f).temperature == AgentConfig().llm_temperature, f.name
