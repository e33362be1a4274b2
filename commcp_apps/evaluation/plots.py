"""PNG figures of a bench report (matplotlib, Agg backend). Every figure names its backend."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
from matplotlib.axes import Axes

from commcp_apps.evaluation.metrics import DEFAULT_TAUS, Band, ci95
from commcp_apps.evaluation.reliability import Reliability

# Okabe & Ito's colour-blind-safe palette, and one marker per series so that the lines
# stay apart in grey-scale too.
SAFE_COLOURS = ("#0072B2", "#E69F00", "#009E73", "#CC79A7", "#D55E00", "#56B4E9", "#F0E442", "#000000")
MARKERS = ("o", "s", "^", "D", "v", "P", "X", "*")

# One colour and one line style (and marker) per method. The colours differ in hue and in
# lightness (grey levels 0.10 to 0.75, at least 0.09 apart: tests/commcp_apps/evaluation/
# test_plots.py), the dash patterns differ too, so the curves stay apart printed in grey;
# the oracle tour is a thin black dotted bound.
STYLES: dict[str, tuple[str, str, str]] = {  # method: (colour, line style, marker)
    "commcp": ("#D55E00", "-", "o"),  # vermillion, solid
    "no-cp": ("#0072B2", "--", "s"),  # blue, dashed
    "com-control": ("#CC79A7", "-.", "^"),  # reddish purple, dash-dot
    "no-answer-sharing": ("#8CCFF2", (0, (1, 1)), "D"),  # type: ignore[dict-item]  # light sky blue, dotted
    "mmeuc": ("#240850", (0, (5, 1, 1, 1, 1, 1)), "v"),  # type: ignore[dict-item]  # dark violet, dash-dot-dot
    "mmfbe": ("#00573F", (0, (8, 2)), "P"),  # type: ignore[dict-item]  # dark green, long dashes
    "oracle-tour": ("#000000", ":", "x"),
}
COLOURS = {name: style[0] for name, style in STYLES.items()}
TOUR = "oracle-tour"


def _style(name: str, k: int) -> tuple[str, Any, str]:
    if name in STYLES:
        return STYLES[name]
    return SAFE_COLOURS[k % len(SAFE_COLOURS)], "-", MARKERS[k % len(MARKERS)]


@dataclass(frozen=True)
class Panel:
    """One SR-versus-NTC axes: its curves, the NTC range shown and whether the SR axis is
    fitted to the methods' curves (the oracle tour may then run off the top, and says so)."""

    title: str
    bands: dict[str, Band]
    xmax: float = 1.0
    fit_y: bool = False


def _y_range(panel: Panel) -> tuple[float, float]:
    if not panel.fit_y:
        return 0.0, 1.02
    shown = [i for i, t in enumerate(DEFAULT_TAUS) if t <= panel.xmax]
    lows = [b.low[i] for n, b in panel.bands.items() if n != TOUR for i in shown]
    highs = [b.high[i] for n, b in panel.bands.items() if n != TOUR for i in shown]
    if not lows:
        return 0.0, 1.02
    pad = 0.05 * max(max(highs) - min(lows), 0.05)
    return max(0.0, min(lows) - pad), min(1.02, max(highs) + pad)


def _axes_sr(ax: Axes, panel: Panel) -> None:
    for k, (name, band) in enumerate(panel.bands.items()):
        colour, style, _ = _style(name, k)
        width = 1.2 if name == TOUR else 1.7
        label = f"{name} (n={band.n})" if band.n else name
        ax.plot(DEFAULT_TAUS, band.mean, linestyle=style, color=colour, label=label, linewidth=width)
        if band.low != band.high:
            ax.fill_between(DEFAULT_TAUS, band.low, band.high, color=colour, alpha=0.1, linewidth=0)
    low, high = _y_range(panel)
    tour = panel.bands.get(TOUR)
    if tour is not None and max(tour.mean) > high:
        reach = next(t for t, v in zip(DEFAULT_TAUS, tour.mean, strict=True) if v > high)
        ax.annotate(
            f"oracle tour: above the axis from NTC {reach:.2f}",
            (0.98, 0.97),
            xycoords="axes fraction",
            ha="right",
            va="top",
            fontsize=7.5,
        )
    ax.set_xlim(0.0, panel.xmax)
    ax.set_ylim(low, high)
    ax.set_xlabel("NTC (time / T_max)")
    ax.set_ylabel("SR (correct answers by then)")
    ax.set_title(panel.title, fontsize=10)
    ax.grid(alpha=0.3)


def sr_panels(panels: Sequence[Panel], backend: str, path: Path) -> Path:
    """The panels side by side, one legend beside the last (never over a curve)."""
    if not panels:
        return path
    fig, axes = plt.subplots(1, len(panels), figsize=(4.6 * len(panels) + 1.8, 4.2), squeeze=False)
    for ax, panel in zip(axes[0], panels, strict=True):
        _axes_sr(ax, panel)
    axes[0][-1].legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.02, 1.0))
    title = f"SR vs NTC (band: 95 % t-interval of the mean over the n episodes) — backend: {backend}"
    if len(panels) == 1:  # one panel is too narrow for the title on one line
        title = title.replace(" — ", "\n")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def grey(colour: str) -> float:
    """A colour's grey level (0 black .. 1 white) as a grey-scale print renders it (ITU-R 601 luma)."""
    r, g, b = (int(colour[i : i + 2], 16) / 255 for i in (1, 3, 5))
    return 0.299 * r + 0.587 * g + 0.114 * b


NO_DATA = "no data"


def _bar_marks(ax: Axes, cells: list[tuple[float, tuple[float, float, int] | None]], errs: list[float]) -> None:
    """``n=`` beyond each bar's error bar, "no data" where a series has no bar."""
    shown = [(x, c) for x, c in cells if c is not None]
    for (x, (mean, _, n)), err in zip(shown, errs, strict=True):
        y = mean + err if mean >= 0 else mean - err
        ax.annotate(f"n={n}", (x, y), ha="center", va="bottom" if mean >= 0 else "top", fontsize=6.5)
    for x, c in cells:
        if c is None:
            ax.text(x, 0.0, NO_DATA, rotation=90, ha="center", va="bottom", fontsize=6.5, color="grey")


HATCHES = ("", "//", "..", "xx", "\\\\", "++", "oo", "--")


def _series_bars(
    ax: Axes, k: int, name: str, cells: list[tuple[float, tuple[float, float, int] | None]], width: float
) -> None:
    """Series ``name``'s bars (the colour and hatch of its place ``k``) at ``cells``, with
    their error bars and marks."""
    shown = [(x, c) for x, c in cells if c is not None]
    errs = [0.0 if math.isnan(ci95(se, n)) else ci95(se, n) for _, (_, se, n) in shown]
    look: dict[str, Any] = {"color": _style(name, k)[0], "hatch": HATCHES[k % len(HATCHES)], "edgecolor": "white"}
    ax.bar(
        [x for x, _ in shown],
        [c[0] for _, c in shown],
        width,
        yerr=errs,
        capsize=3,
        label=name,
        **look,
        linewidth=0.3,
        error_kw={"elinewidth": 1.0},
    )
    _bar_marks(ax, cells, errs)


def bars(
    groups: dict[str, dict[str, tuple[float, float, int]]], ylabel: str, title: str, backend: str, path: Path
) -> Path:
    """Grouped bars with 95 % t-interval error bars, ``n`` under each bar:
    ``groups[x_label][series] = (mean, se, n)``; a series without data in a group is a
    "no data" mark, never a bar of height zero."""
    labels = list(groups)
    present = {s for g in groups.values() for s in g}
    series = [s for s in STYLES if s in present] + sorted(present - set(STYLES))
    width = 0.8 / max(1, len(series))
    fig, ax = plt.subplots(figsize=(max(5.0, 1.2 * len(labels) + 2) + 1.6, 4.0))
    for k, name in enumerate(series):
        xs = [i + (k - (len(series) - 1) / 2) * width for i in range(len(labels))]
        _series_bars(ax, k, name, [(x, groups[label].get(name)) for x, label in zip(xs, labels, strict=True)], width)
    ax.set_xticks(range(len(labels)), labels)
    ax.set_ylabel(ylabel)
    ax.axhline(0.0, color="grey", linewidth=0.8)
    ax.set_title(
        f"{title}\nbars: mean and 95 % t-interval over the n pairs (n at each bar)\nbackend: {backend}", fontsize=10
    )
    if series:
        ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))  # beside the bars, never over them
    ax.grid(alpha=0.3, axis="y")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def lines(
    xs: Sequence[float],
    series: dict[str, list[tuple[float, float, int]]],
    xlabel: str,
    ylabel: str,
    title: str,
    backend: str,
    path: Path,
) -> Path:
    """One line per series through ``(mean, se, n)`` points with 95 % t-interval error bars."""
    fig, ax = plt.subplots(figsize=(6.8, 4.0))
    shift = 1.0 + 0.015 * (len(series) - 1)  # multiplicative offsets on the log axis keep bars apart
    for k, (name, points) in enumerate(series.items()):
        colour, style, marker = _style(name, k)
        at = [x * shift ** (k - (len(series) - 1) / 2) for x in xs]
        errs = [0.0 if math.isnan(ci95(se, n)) else ci95(se, n) for _, se, n in points]
        counts = sorted({n for _, _, n in points})
        label = f"{name} (n={'/'.join(map(str, counts))})"
        ys = [v for v, _, _ in points]
        ax.errorbar(at, ys, yerr=errs, color=colour, linestyle=style, marker=marker, capsize=3, label=label)
    ax.set_xscale("log", base=2)
    ax.set_xticks(list(xs), [f"{x:g}" for x in xs])
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(f"{title}\nerror bars: 95 % t-interval over the n episodes — backend: {backend}", fontsize=10)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def reliability_diagram(series: dict[str, Reliability], title: str, path: Path, min_count: int = 10) -> Path:
    """Accuracy per confidence bin against the diagonal (top; bins with fewer than
    ``min_count`` queries left out), each series' share of its queries per bin (bottom);
    one line (colour and marker) per series."""
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(6.4, 7.2), sharex=True, gridspec_kw={"height_ratios": [3, 1.3]})
    top.plot([0, 1], [0, 1], ":", color="grey", linewidth=1.2, label="calibrated (diagonal)")
    for k, (name, rel) in enumerate(series.items()):
        _reliability_line(top, k, name, rel, min_count)
        _share_bars(bottom, k, name, rel, len(series))
    top.set_xlim(0.0, 1.0)
    top.set_ylim(0.0, 1.02)
    top.set_ylabel("accuracy in the bin")
    top.set_title(title, fontsize=10)
    top.grid(alpha=0.3)
    top.legend(fontsize=7.5, loc="upper left")
    bottom.set_xlabel(f"confidence (top probability); markers at each bin's mean confidence (bins of >= {min_count})")
    bottom.set_ylabel("share of queries")
    bottom.set_xticks([i / 10 for i in range(11)])
    bottom.grid(alpha=0.3, axis="y")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _reliability_line(ax: Axes, k: int, name: str, rel: Reliability, min_count: int) -> None:
    """Series ``k``'s accuracy at the mean confidence of each bin of ``min_count`` or more."""
    filled = rel.populated(min_count)
    ax.plot(
        [b.confidence for b in filled],
        [b.accuracy for b in filled],
        "-",
        marker=MARKERS[k % len(MARKERS)],
        color=SAFE_COLOURS[k % len(SAFE_COLOURS)],
        markersize=6,
        linewidth=1.4,
        label=f"{name} (n={rel.n}, ECE {rel.ece:.3f})",
    )


def _share_bars(ax: Axes, k: int, name: str, rel: Reliability, count: int) -> None:
    """Series ``k`` of ``count``: the share of its queries in each bin, side by side with the others."""
    lo = [b.lo for b in rel.bins]
    step = rel.bins[0].hi - rel.bins[0].lo if rel.bins else 0.1
    width = step / (count + 1)
    shares = [b.count / max(rel.n, 1) for b in rel.bins]
    ax.bar(
        [x + (k + 1) * width for x in lo],
        shares,
        width,
        color=SAFE_COLOURS[k % len(SAFE_COLOURS)],
        label=name,
        hatch=("", "//", "..", "xx", "\\\\", "++", "oo", "--")[k % 8],
        edgecolor="white",
        linewidth=0.3,
    )


CB_SAFE = tuple(zip(SAFE_COLOURS, MARKERS, strict=True))


def _axes_paired(ax: Axes, levels: Sequence[str], series: dict[str, list[tuple[float, float]]], ylabel: str) -> None:
    """Points ``(mean, half-width)`` per level for each series (unjoined: the levels are categories), error bars
    of that half-width, a zero line."""
    shift = 0.08
    for k, (name, points) in enumerate(series.items()):
        colour, marker = CB_SAFE[k % len(CB_SAFE)]
        xs = [i + (k - (len(series) - 1) / 2) * shift for i in range(len(levels))]
        ys = [p[0] for p in points]
        errs = [0.0 if math.isnan(p[1]) else p[1] for p in points]  # no bar where it is undefined (nan)
        ax.errorbar(
            xs, ys, yerr=errs, color=colour, marker=marker, markersize=7, linestyle="none", capsize=4, label=name
        )
    ax.axhline(0.0, color="black", linewidth=0.9)
    ax.set_xticks(range(len(levels)), list(levels), rotation=15)
    ax.set_xlim(-0.5, len(levels) - 0.5)
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3, axis="y")


def paired_levels(
    levels: Sequence[str],
    panels: Sequence[tuple[str, dict[str, list[tuple[float, float]]]]],
    title: str,
    backend: str,
    path: Path,
) -> Path:
    """One axes per panel ``(y label, {series: [(mean, half-width) per level]})`` over categorical levels."""
    fig, axes = plt.subplots(1, len(panels), figsize=(5.6 * len(panels), 4.4), squeeze=False)
    for ax, (ylabel, series) in zip(axes[0], panels, strict=True):
        _axes_paired(ax, levels, series, ylabel)
    if panels and panels[0][1]:
        axes[0][0].legend(fontsize=8, loc="best")
    fig.suptitle(f"{title}\nbackend: {backend}", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
