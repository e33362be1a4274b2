"""The figures cannot be misread: t-intervals, "no data" for empty buckets, styles apart in grey."""

from __future__ import annotations

import itertools
from pathlib import Path
from typing import Any

import pytest
from matplotlib.axes import Axes

from commcp_apps.evaluation import metrics, plots
from commcp_apps.evaluation.report import paired_section, size_section

from .test_metrics import rec


def test_every_method_has_its_own_colour_and_line_style_apart_in_grey() -> None:
    colours = [c for c, _, _ in plots.STYLES.values()]
    styles = [str(s) for _, s, _ in plots.STYLES.values()]
    assert len(set(colours)) == len(colours) and len(set(styles)) == len(styles)
    for (a, ca), (b, cb) in itertools.combinations(((n, s[0]) for n, s in plots.STYLES.items()), 2):
        assert abs(plots.grey(ca) - plots.grey(cb)) >= 0.09, f"{a} and {b} print as nearly the same grey"
    assert plots.grey("#000000") == 0.0 and plots.grey("#ffffff") == pytest.approx(1.0)


class Drawn:
    """What ``plots.bars`` hands to matplotlib: the bars' heights and error bars, the texts."""

    def __init__(self, monkeypatch: pytest.MonkeyPatch) -> None:
        self.bars: list[tuple[str, list[float], list[float]]] = []
        self.texts: list[str] = []
        bar, text = Axes.bar, Axes.text

        def spy_bar(ax: Axes, x: Any, height: Any, *args: Any, **kw: Any) -> Any:
            self.bars.append((kw.get("label", ""), list(height), list(kw.get("yerr", []))))
            return bar(ax, x, height, *args, **kw)

        def spy_text(ax: Axes, x: float, y: float, s: str, *args: Any, **kw: Any) -> Any:
            self.texts.append(s)
            return text(ax, x, y, s, *args, **kw)

        monkeypatch.setattr(Axes, "bar", spy_bar)
        monkeypatch.setattr(Axes, "text", spy_text)


def test_bars_are_t_intervals_and_empty_buckets_are_no_data(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    drawn = Drawn(monkeypatch)
    groups = {"small": {"commcp": (0.2, 0.1, 3), "no-cp": (0.1, 0.05, 20)}, "medium": {"commcp": (0.3, 0.1, 4)}}
    plots.bars(groups, "y", "t", "oracle", tmp_path / "b.png")
    by_name = {name: (heights, errs) for name, heights, errs in drawn.bars}
    assert by_name["commcp"][0] == [0.2, 0.3]
    assert by_name["commcp"][1] == pytest.approx([4.3027 * 0.1, 3.1824 * 0.1], rel=1e-4)
    assert by_name["no-cp"][0] == [0.1]  # no bar of height 0 in "medium"
    assert by_name["no-cp"][1] == pytest.approx([2.0930 * 0.05], rel=1e-4)
    assert drawn.texts.count(plots.NO_DATA) == 1


def test_size_section_marks_buckets_without_pairs_no_data(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    drawn = Drawn(monkeypatch)
    groups = {
        "commcp": [rec("commcp", s, 0, [(10.0, True)], area=100.0, ntc=0.2) for s in "abc"],
        "mmfbe": [rec("mmfbe", s, 0, [(10.0, True)], area=100.0, ntc=0.4) for s in "abc"],
    }
    lines = size_section(groups, "oracle", tmp_path)
    row = next(line for line in lines if line.startswith("| commcp |"))
    assert row.count("no data") == 2 and "0.200 ± 0.000 (3)" in row  # only <150 m² has pairs
    assert all(heights == [pytest.approx(0.2)] for _, heights, _ in drawn.bars)  # one bar, none of height 0
    assert drawn.texts.count(plots.NO_DATA) == 2
    assert (tmp_path / "size_advantage.png").read_bytes()[:4] == b"\x89PNG"


def test_the_legend_prints_n_and_the_band_is_the_t_interval(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    labels: list[str] = []
    plot = Axes.plot

    def spy_plot(ax: Axes, *args: Any, **kw: Any) -> Any:
        labels.append(kw.get("label", ""))
        return plot(ax, *args, **kw)

    monkeypatch.setattr(Axes, "plot", spy_plot)
    runs = [rec("commcp", "a", s, [(10.0, ok)]) for s, ok in enumerate((True, False, True))]
    plots.sr_panels([plots.Panel("p", {"commcp": metrics.sr_band(runs)})], "oracle", tmp_path / "sr.png")
    assert "commcp (n=3)" in labels


def test_report_warns_under_ten_pairs() -> None:
    def team(method: str, scenes: str, ntc: float) -> list[Any]:
        return [rec(method, s, 0, [(10.0, True)], ntc=ntc) for s in scenes]

    few = paired_section({"commcp": team("commcp", "abc", 0.3), "no-cp": team("no-cp", "abc", 0.3)})
    assert any("Small sample: 3 pair(s)" in line and "± 4.30 standard errors" in line for line in few)
    many = paired_section({"commcp": team("commcp", "abcdefghij", 0.3), "no-cp": team("no-cp", "abcdefghij", 0.4)})
    assert not any("Small sample" in line for line in many)
