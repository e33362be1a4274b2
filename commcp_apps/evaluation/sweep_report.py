"""``commcp eval report RESULTS`` on a sweep directory: one table per level, paired differences.

A sweep directory holds no records itself, only level subdirectories that do (what
``commcp eval run RESULTS --sweep llm`` writes). Per level: the usual summary per method,
and CommCP − No-CP and CommCP − Com-Control in NTC and final SR, paired by (scene, seed)
(the scene by its file's hash), as mean ± standard error over the pairs. ``sweep.png``
plots the NTC and final-SR differences per level.
"""

from __future__ import annotations

import json
import math
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from commcp_apps.evaluation import analysis as a
from commcp_apps.evaluation import metrics as m
from commcp_apps.evaluation import plots
from commcp_apps.evaluation.records import (
    OK,
    RECORDS_FILE,
    EpisodeRecord,
    Provenance,
    RecordFile,
    file_sha256,
    succeeded,
)
from commcp_apps.evaluation.report import code_versions, commands, fmt, summary_table
from commcp_apps.evaluation.sweep import LLM_LEVELS
from commcp_runtime.files import write_atomic

COMPARISONS = (("commcp", "no-cp"), ("commcp", "com-control"))
LABELS = {"commcp": "CommCP", "no-cp": "No-CP", "com-control": "Com-Control"}
VALUES: tuple[tuple[str, Callable[[EpisodeRecord], float]], ...] = (
    ("SR@0.4", m.sr_of(0.4)),
    ("NTC", m.ntc_of),
    ("final SR", m.final_sr_of),
)

DEFINITIONS = """\
- Each level is its own bench run in `<level>/`; its table and differences use only the
  (scene, seed) pairs every method of that level ran (scenes identified by their file's sha256).
- **SR@0.4 / SR@0.8**: fraction of questions answered correctly by 0.4·T_max / 0.8·T_max;
  **final SR**: the episode's success rate; **NTC**: completion time / T_max; **messages**:
  charged publications per episode (all robots): calibrated messages plus shared answers.
- **Δ CommCP − X**: mean over the n pairs of value(CommCP) − value(X), ± one standard error
  (sample standard deviation / √n; `–` below 2 pairs). Positive ΔSR@0.4: CommCP has more
  questions right by 0.4·T_max; negative ΔNTC: CommCP finishes earlier; positive Δfinal SR:
  CommCP answers more questions correctly.
- **CP thresholds** (from the level's thresholds file, if it is unchanged since the run): a
  partner's observed object is sent as "same" (A) when the LLM gives A a probability ≥ a,
  as "relevant" (B) when it gives B ≥ b; ε₁ is the calibration's miscoverage level."""


@dataclass(frozen=True)
class LevelData:
    name: str
    path: Path
    latest: list[EpisodeRecord]  # the latest record per run id, failed ones included
    groups: dict[str, list[EpisodeRecord]]  # per method, on the pairs all methods ran
    left_out: int  # finished records of other settings

    def diff(self, ours: str, other: str, value: Callable[[EpisodeRecord], float]) -> m.Paired:
        return m.paired_difference(self.groups.get(ours, []), self.groups.get(other, []), value)


def level_dirs(results_dir: Path) -> list[Path]:
    """Subdirectories holding records: the known levels in sweep order, then any others by name."""
    found = [p for p in results_dir.iterdir() if (p / RECORDS_FILE).is_file()] if results_dir.is_dir() else []
    order = {name: i for i, name in enumerate(LLM_LEVELS)}
    return sorted(found, key=lambda p: (order.get(p.name, len(order)), p.name))


def is_sweep(results_dir: Path) -> bool:
    return not (results_dir / RECORDS_FILE).exists() and bool(level_dirs(results_dir))


def one_setting(records: Sequence[EpisodeRecord]) -> tuple[list[EpisodeRecord], int]:
    """The records of the most common (overrides, run-id variant) setting, and how many others."""
    kept, other = a.one_override_set(records)
    counts = Counter(a.variant(r) for r in kept)
    if not counts:
        return [], other
    variant = max(counts, key=lambda v: (counts[v], v == ""))
    same = [r for r in kept if a.variant(r) == variant]
    return same, other + len(kept) - len(same)


def load_level(path: Path) -> LevelData:
    latest = list(RecordFile(path / RECORDS_FILE).latest().values())
    ok, left_out = one_setting(succeeded(latest))
    return LevelData(path.name, path, latest, a.on_common_pairs(a.by_method(ok)), left_out)


def fmt_paired(p: m.Paired, digits: int = 3) -> str:
    if p.n == 0:
        return "–"
    se = "–" if math.isnan(p.se) else f"{p.se:.{digits}f}"
    return f"{p.mean:+.{digits}f} ± {se} (n={p.n})"


def overview_table(levels: Sequence[LevelData]) -> list[str]:
    heads = [f"Δ{v} {LABELS[x]} − {LABELS[y]}" for v, _ in VALUES for x, y in COMPARISONS]
    rows = ["| level | " + " | ".join(heads) + " |", "|---|" + "---:|" * len(heads)]
    for lv in levels:
        cells = [fmt_paired(lv.diff(x, y, fn)) for _, fn in VALUES for x, y in COMPARISONS]
        rows.append(f"| {lv.name} | " + " | ".join(cells) + " |")
    return rows


def diff_table(lv: LevelData) -> list[str]:
    rows = [
        "| comparison | " + " | ".join(f"Δ{v} (mean ± SE)" for v, _ in VALUES) + " |",
        "|---|" + "---:|" * len(VALUES),
    ]
    for x, y in COMPARISONS:
        rows.append(
            f"| {LABELS[x]} − {LABELS[y]} | " + " | ".join(fmt_paired(lv.diff(x, y, fn)) for _, fn in VALUES) + " |"
        )
    return rows


def thresholds_facts(lv: LevelData) -> str:
    """The level's CP thresholds, read from the file its episodes recorded (if unchanged)."""
    recs = [r for v in lv.groups.values() for r in v]
    prov = recs[0].provenance if recs else Provenance()
    path = prov.thresholds or ""
    if not path:
        return "CP thresholds: not recorded."
    if file_sha256(path) != prov.thresholds_sha256:
        return f"CP thresholds: `{path}` is missing or changed since the run."
    th = json.loads(Path(path).read_text())
    return (
        f"CP thresholds (`{Path(path).name}`, model {th.get('model')}): a = {fmt(float(th['a']), 3)}, "
        f"b = {fmt(float(th['b']), 3)}, ε₁ = {th.get('eps1_a')} (A) / {th.get('eps1_b')} (B), "
        f"calibrated on {th.get('n_a')} + "
        f"{th.get('n_b')} pairs."
    )


def profile_facts(name: str) -> str:
    """The stand-in's LLM parameters for this profile, as the current code defines them."""
    from inference_worker.backends.standin import PROFILES

    if name not in PROFILES:
        return "Stand-in LLM profile: not a known profile."
    p = PROFILES[name]
    return (
        f"Stand-in LLM profile (current code): signal {p.llm_signal:g}, relevance bias "
        f"{p.llm_relevance_bias:g}, overconfidence {p.llm_overconfidence:g}."
    )


def level_section(lv: LevelData, own_report: bool) -> list[str]:
    failed = sum(r.status != OK for r in lv.latest)
    out = [
        f"## Level `{lv.name}`",
        "",
        f"{sum(map(len, lv.groups.values()))} episodes in the table, {failed} failed, {lv.left_out} of other "
        f"settings left out. {profile_facts(lv.name)} {thresholds_facts(lv)}",
        "",
    ]
    if not lv.groups:
        return [*out, "(no finished episodes)", ""]
    out += [*summary_table(lv.groups), "", *diff_table(lv), ""]
    if own_report:
        out += [f"Full report of this level: [{lv.name}/report.md]({lv.name}/report.md).", ""]
    return out


def sweep_backend(levels: Sequence[LevelData]) -> str:
    """The backend of every figure: the LLM backend with ``<level>`` for the swept name, the VLM."""
    provs = [r.provenance for lv in levels for v in lv.groups.values() for r in v]
    llm = sorted({("?" if p.llm is None else p.llm).partition(":")[0] for p in provs}) or ["?"]
    vlm = sorted({"?" if p.vlm is None else p.vlm for p in provs}) or ["?"]
    return f"llm={'/'.join(llm)}:<level> vlm={', '.join(vlm)}"


def sweep_figure(levels: Sequence[LevelData], backend: str, out: Path) -> list[str]:
    names = [lv.name for lv in levels]
    panels = []
    for label, fn in VALUES:
        diffs = {f"{LABELS[x]} − {LABELS[y]}": [lv.diff(x, y, fn) for lv in levels] for x, y in COMPARISONS}
        series = {k: [(d.mean, m.ci95(d.se, d.n)) for d in v] for k, v in diffs.items() if any(d.n for d in v)}
        panels.append((f"paired Δ{label} (mean, 95 % t-interval)", series))
    plots.paired_levels(
        names, panels, "LLM sensitivity sweep: CommCP's paired differences per level", backend, out / "sweep.png"
    )
    return ["![paired differences per level](sweep.png)"]


def write_sweep_report(results_dir: Path, level_reports: bool = True) -> Path:
    """``report.md`` and ``sweep.png`` of a sweep directory (each level's own report too, by default)."""
    levels = [load_level(p) for p in level_dirs(results_dir)]
    if level_reports:
        from commcp_apps.evaluation.report import write_report

        for lv in levels:
            if lv.groups:
                write_report(lv.path)
    ok = [r for lv in levels for v in lv.groups.values() for r in v]
    backend = sweep_backend(levels)
    body = [
        "# CommCP sensitivity sweep: LLM reliability and calibration",
        "",
        f"Backend: **{backend}** (the oracle stand-in; `<level>` is the LLM profile). Levels: "
        f"{', '.join(f'`{lv.name}`' for lv in levels)}. Code: {code_versions(ok)}.",
        "",
        "## Definitions",
        "",
        DEFINITIONS,
        "",
        "## Paired differences per level",
        "",
        *overview_table(levels),
        "",
        *sweep_figure(levels, backend, results_dir),
        "",
    ]
    for lv in levels:
        body += level_section(lv, level_reports and bool(lv.groups))
    body += commands(results_dir)
    path = results_dir / "report.md"
    write_atomic(path, "\n".join(body) + "\n")
    return path
