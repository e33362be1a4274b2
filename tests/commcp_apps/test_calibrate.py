"""The calibration command's report lines."""

from __future__ import annotations

from agents.conformal import CoverageReport, Thresholds
from commcp_apps.calibrate import coverage_report, report

TH = Thresholds(a=0.7, b=0.4, eps1_a=0.4, eps1_b=0.18, n_a=30, n_b=31, model="m", backend="b")


def test_the_check_reports_each_options_coverage_against_its_own_target() -> None:
    line = coverage_report(TH, CoverageReport(coverage_a=0.61, coverage_b=0.85, coverage=0.73, mean_set_size=1.2, n=40))
    assert "A 0.610 (target >= 0.60)" in line and "B 0.850 (target >= 0.82)" in line
    assert "overall 0.730" in line and "n=40" in line


def test_the_calibration_line_names_each_options_miscoverage() -> None:
    line = report(TH)
    assert "threshold A 0.7000 (eps1_a 0.4, n=30)" in line and "threshold B 0.4000 (eps1_b 0.18, n=31)" in line
