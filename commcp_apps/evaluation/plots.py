"""PNG figures of a bench report (matplotlib, Agg backend). Every figure names its backend."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
from matplotlib.axes import Axes

from commcp_apps.evaluation.metrics import DEFAULT_TAUS, Band
from commcp_apps.evaluation.reliability import Reliability

COLOURS = {
    "commcp": "tab:red",
    "no-cp": "tab:orange",
    "com-control": "tab:purple",
    "no-answer-sharing": "tab:brown",
    "mmeuc": "tab:blue",
    "mmfbe": "tab:green",
    "oracle-tour": "black",
}


def _axes_sr(ax: Axes, bands: dict[str, Band], title: str, xmax: float) -> None:
    for name, band in bands.items():
        colour = COLOURS.get(name)
        style = "--" if name == "oracle-tour" else "-"
        ax.plot(DEFAULT_TAUS, band.mean, style, color=colour, label=name, linewidth=1.6)
        if band.low != band.high:
            ax.fill_between(DEFAULT_TAUS, band.low, band.high, color=colour, alpha=0.18, linewidth=0)
    ax.set_xlim(0.0, xmax)
    ax.set_ylim(0.0, 1.02)
    ax.set_xlabel("NTC (time / T_max)")
    ax.set_ylabel("SR (correct answers by then)")
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3)


def sr_panels(panels: Sequence[tuple[str, dict[str, Band], float]], backend: str, path: Path) -> Path:
    """One SR-versus-NTC axes per panel ``(title, bands, NTC axis limit)``."""
    if not panels:
        return path
    fig, axes = plt.subplots(1, len(panels), figsize=(5.0 * len(panels), 4.2), squeeze=False)
    for ax, (title, bands, xmax) in zip(axes[0], panels, strict=True):
        _axes_sr(ax, bands, title, xmax)
    axes[0][0].legend(fontsize=8, loc="lower right")
    title = f"SR vs NTC (band: min..max over seeds) — backend: {backend}"
    if len(panels) == 1:  # one panel is too narrow for the title on one line
        title = title.replace(" — ", "\n")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def bars(groups: dict[str, dict[str, float]], ylabel: str, title: str, backend: str, path: Path) -> Path:
    """Grouped bars: ``groups[x_label][series] = value``."""
    labels = list(groups)
    present = {s for g in groups.values() for s in g}
    series = [s for s in COLOURS if s in present] + sorted(present - set(COLOURS))
    width = 0.8 / max(1, len(series))
    fig, ax = plt.subplots(figsize=(max(5.0, 1.2 * len(labels) + 2) + 1.6, 4.0))
    for k, name in enumerate(series):
        xs = [i + (k - (len(series) - 1) / 2) * width for i in range(len(labels))]
        ax.bar(xs, [groups[label].get(name, 0.0) for label in labels], width, label=name, color=COLOURS.get(name))
    ax.set_xticks(range(len(labels)), labels)
    ax.set_ylabel(ylabel)
    ax.axhline(0.0, color="grey", linewidth=0.8)
    ax.set_title(f"{title}\nbackend: {backend}", fontsize=10)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))  # beside the bars, never over them
    ax.grid(alpha=0.3, axis="y")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def lines(
    xs: Sequence[float], series: dict[str, list[float]], xlabel: str, ylabel: str, title: str, backend: str, path: Path
) -> Path:
    fig, ax = plt.subplots(figsize=(5.5, 4.0))
    for name, ys in series.items():
        ax.plot(xs, ys, "o-", color=COLOURS.get(name), label=name)
    ax.set_xscale("log", base=2)
    ax.set_xticks(list(xs), [f"{x:g}" for x in xs])
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(f"{title}\nbackend: {backend}", fontsize=10)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


# Okabe & Ito's colour-blind-safe palette, and one marker per series so that the lines
# stay apart in grey-scale too.
SAFE_COLOURS = ("#0072B2", "#E69F00", "#009E73", "#CC79A7", "#D55E00", "#56B4E9", "#F0E442", "#000000")
MARKERS = ("o", "s", "^", "D", "v", "P", "X", "*")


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
    """Points ``(mean, se)`` per level for each series (unjoined: the levels are categories), ±1 SE bars, a zero
    line."""
    shift = 0.08
    for k, (name, points) in enumerate(series.items()):
        colour, marker = CB_SAFE[k % len(CB_SAFE)]
        xs = [i + (k - (len(series) - 1) / 2) * shift for i in range(len(levels))]
        ys = [p[0] for p in points]
        errs = [0.0 if math.isnan(p[1]) else p[1] for p in points]  # no bar where the SE is undefined (nan)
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
    """One axes per panel ``(y label, {series: [(mean, se) per level]})`` over categorical levels."""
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
