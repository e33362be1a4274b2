"""``commcp eval report RESULTS``: Markdown + PNG plots from the JSONL records."""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Sequence
from pathlib import Path

from commcp_apps.evaluation import analysis as a
from commcp_apps.evaluation import claims, exploration, plots
from commcp_apps.evaluation import metrics as m
from commcp_apps.evaluation.messages import message_effect_table
from commcp_apps.evaluation.plots import NO_DATA
from commcp_apps.evaluation.records import OK, RECORDS_FILE, EpisodeRecord, Provenance, RecordFile, succeeded
from commcp_runtime.files import write_atomic

DEFINITIONS = """\
- **SR(τ)**: per episode, the fraction of its questions answered *correctly* at a time ≤ τ·T_max
  (`time_answered / t_max` of correct answers; forced end-of-episode answers count at their time);
  averaged over episodes. Curves: mean over all n episodes (n in the legend); band: its 95 %
  confidence interval from Student's t at n − 1 degrees of freedom (± t·SE: t = 4.30 at n = 3,
  2.26 at 10, 2.09 at 20, → 1.96); a zoom panel shows NTC up to where every method's
  curve reaches 95 % of its value before the answers forced at T_max (at most 0.5), its SR
  axis fitted to the methods (the oracle tour may run off its top). **SR@0.4 / SR@0.8** are SR(0.4), SR(0.8).
- **final SR**: the episode's `success_rate` (all answers, forced included); **completion**: the
  episode's `completion_time` (s, the time the last question was answered); **NTC**:
  completion / T_max with T_max = 75·√area s; **messages**: charged publications per episode,
  all robots: calibrated messages (`messages_sent`) plus shared answers (`answers_shared`),
  each costing 1 / message rate;
  **of which answers**: the shared answers among them (– for records made before the two
  were counted apart, whose `messages_sent` counted both).
- **NTC advantage over MMFBE** in a size bucket: mean ± standard error over the (scene, seed)
  pairs both ran of NTC(MMFBE) − NTC(method) (number of pairs in brackets); positive = the
  method completes earlier than MMFBE. Error bars in the figures: the 95 % t-interval over
  the n pairs (n printed at each bar); a bucket a method has no pair in is marked "no data".
- **oracle tour** (upper bound): each robot, from its start pose, walks a greedy + 2-opt tour to the
  nearest reachable cell of every evidence object of its own questions (NavGrid 8-connected
  shortest paths, 1 m/s); a question counts as correctly answered when its last evidence object is
  reached; team time = max over robots. No viewing, turning, messages or reasoning time.
- Comparisons use only the (scene, seed) pairs every compared group ran.
- **The paper's claims**: each interval is clustered by scene: per scene, the mean over the seeds
  both groups ran of a − b; then the mean over scenes ± t·SE at (scenes − 1) degrees of freedom.
  Verdicts follow a rule: a claimed order *matches* when the interval excludes 0 on the paper's
  side, *differs* when it excludes 0 on the other, and is *not resolved* when it holds 0; a
  claimed likeness (≈) *matches* within ±0.05 and *differs* wholly outside it; a claimed number
  *matches* when the interval holds it."""


def _or(value: str | None, missing: str) -> str:
    """A provenance field, or ``missing`` where the record lacks it."""
    return missing if value is None else value


def fmt(x: float, digits: int = 2) -> str:
    return f"{x:.{digits}f}"


def summary_table(groups: dict[str, list[EpisodeRecord]], label: str = "method") -> list[str]:
    rows = [
        f"| {label} | episodes | SR@0.4 | SR@0.8 | final SR | completion (s) | NTC | messages | of which answers |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for name, recs in groups.items():
        s = m.summarize(recs)
        rows.append(
            f"| {name} | {s.episodes} | {fmt(s.sr_04)} | {fmt(s.sr_08)} | {fmt(s.final_sr)} | "
            f"{fmt(s.completion_s, 1)} | {fmt(s.ntc, 3)} | {fmt(s.messages, 1)} | "
            f"{'–' if math.isnan(s.answers_shared) else fmt(s.answers_shared, 1)} |"
        )
    return rows


def qtype_table(groups: dict[str, list[EpisodeRecord]]) -> list[str]:
    per = {name: m.accuracy_by_qtype(recs) for name, recs in groups.items()}
    kinds = sorted({k for v in per.values() for k in v})
    rows = ["| method | " + " | ".join(kinds) + " |", "|---|" + "---:|" * len(kinds)]
    rows += [f"| {name} | " + " | ".join(fmt(v[k]) if k in v else "–" for k in kinds) + " |" for name, v in per.items()]
    return ["Final accuracy per question type:", "", *rows]


def zoom_limit(bands: dict[str, m.Band], share: float = 0.95, most: float = 0.5) -> float:
    """The informative NTC range: the smallest multiple of 0.05 by which every method's mean
    curve has reached ``share`` of its value just before NTC 1 (the answers forced at T_max
    jump the last point), within 0.1 .. ``most``."""
    taus = m.DEFAULT_TAUS
    reach = [
        next(t for t, v in zip(taus, band.mean, strict=True) if v >= share * band.mean[-2])
        for name, band in bands.items()
        if name != plots.TOUR and band.mean[-2] > 0
    ]
    if not reach:
        return most
    return min(most, max(0.1, math.ceil(max(reach) * 20 - 1e-9) / 20))


def sr_figures(groups: dict[str, list[EpisodeRecord]], backend: str, out: Path) -> list[str]:
    bands = {name: m.sr_band(recs) for name, recs in groups.items()}
    xmax = zoom_limit(bands)
    # The whole range, then the range where the curves rise with the SR axis fitted to the methods.
    panels_all = [
        plots.Panel("all scenes, NTC 0..1", bands),
        plots.Panel(f"all scenes, zoom: NTC 0..{xmax:g}", bands, xmax, fit_y=True),
    ]
    plots.sr_panels(panels_all, backend, out / "sr_vs_ntc.png")
    panels = []
    for name, lo, hi in m.BUCKETS:
        cut = {k: [r for r in v if lo <= r.summary.area_m2 < hi] for k, v in groups.items()}
        if any(cut.values()):
            n = len({m.scene_of(r) for v in cut.values() for r in v})
            cut_bands = {k: m.sr_band(v) for k, v in cut.items() if v}
            panels.append(plots.Panel(f"{name} ({n} scenes), NTC 0..{xmax:g}", cut_bands, xmax, fit_y=True))
    plots.sr_panels(panels, backend, out / "sr_vs_ntc_by_size.png")
    return ["![SR vs NTC](sr_vs_ntc.png)", "", "![SR vs NTC per scene size](sr_vs_ntc_by_size.png)"]


def size_section(groups: dict[str, list[EpisodeRecord]], backend: str, out: Path) -> list[str]:
    base = groups.get("mmfbe")
    if not base:
        return ["(no MMFBE records: no size analysis)"]
    names = [b[0] for b in m.BUCKETS]
    head = " | ".join(f"{b}: NTC adv. ± SE (pairs)" for b in names)
    rows = [f"| method | {head} |", "|---|" + "---:|" * len(names)]
    bars: dict[str, dict[str, tuple[float, float, int]]] = {b: {} for b in names}
    for name, recs in groups.items():
        if name == "mmfbe":
            continue
        adv = m.ntc_advantage(recs, base)
        rows.append(f"| {name} | " + " | ".join(_paired_cell(adv[b]) if b in adv else NO_DATA for b in names) + " |")
        for b in adv:
            bars[b][name] = (adv[b].mean, adv[b].se, adv[b].n)
    plots.bars(
        bars, "NTC(MMFBE) − NTC(method)", "NTC advantage over MMFBE per scene size", backend, out / "size_advantage.png"
    )
    mean_ntc = ["| method | " + " | ".join(f"{b}: mean NTC" for b in names) + " |", "|---|" + "---:|" * len(names)]
    for name, recs in groups.items():
        per = m.group(recs, lambda r: m.bucket_of(r.summary.area_m2))
        mean_ntc.append(
            f"| {name} | " + " | ".join(fmt(m.summarize(per[b]).ntc, 3) if b in per else NO_DATA for b in names) + " |"
        )
    return [*rows, "", *mean_ntc, "", "![NTC advantage over MMFBE](size_advantage.png)"]


def _paired_cell(p: m.Paired) -> str:
    """``mean ± SE (pairs)``."""
    se = "" if math.isnan(p.se) else f" ± {fmt(p.se, 3)}"
    return f"{fmt(p.mean, 3)}{se} ({p.n})"


def rate_section(records: Sequence[EpisodeRecord], backend: str, out: Path) -> list[str]:
    sweep = a.rate_sweep(records)
    if not sweep:
        return ["(no message-rate sweep in these results)"]
    lines_out: list[str] = []
    series: dict[str, list[tuple[float, float, int]]] = {}
    rates: list[float] = []
    for name, per_rate in sweep.items():
        lines_out += [f"**{name}**", "", *summary_table({f"{k:g}/s": v for k, v in per_rate.items()}, "rate"), ""]
        rates = sorted(set(rates) | set(per_rate))
        series[name] = [
            (*m.mean_se([x.summary.success_rate for x in per_rate.get(r, [])]), len(per_rate.get(r, []))) for r in rates
        ]
    if all(len(v) == len(rates) for v in series.values()):
        plots.lines(
            rates,
            series,
            "message rate (messages/s)",
            "final SR (mean over episodes)",
            "Message-rate sweep",
            backend,
            out / "message_rate.png",
        )
        lines_out.append("![message-rate sweep](message_rate.png)")
    return lines_out


def team_section(records: Sequence[EpisodeRecord]) -> list[str]:
    sizes = a.team_sizes(records)
    if not sizes:
        return ["(no run with another team size in these results)"]
    out: list[str] = []
    for name, per in sizes.items():
        out += [f"**{name}**", "", *summary_table({f"{k} robots": v for k, v in per.items()}, "team"), ""]
    return out


def oracle_section(groups: dict[str, list[EpisodeRecord]], tours: list[EpisodeRecord]) -> list[str]:
    if not tours:
        return []
    t = m.summarize(tours)
    rows = [
        f"Oracle tour over the same {len(tours)} (scene, seed) pairs: mean completion "
        f"{fmt(t.completion_s, 1)} s, mean NTC {fmt(t.ntc, 3)}.",
        "",
        "| method | completion / oracle-tour completion (mean of per-episode ratios) |",
        "|---|---:|",
    ]
    tour_time = {m.pair_key(r): r.summary.completion_time for r in tours}
    for name, recs in groups.items():
        ratios = [
            r.summary.completion_time / tour_time[m.pair_key(r)] for r in recs if tour_time.get(m.pair_key(r), 0.0) > 0
        ]
        rows.append(f"| {name} | {fmt(sum(ratios) / len(ratios)) if ratios else '–'} |")
    return rows


def header(all_recs: list[EpisodeRecord], ok: list[EpisodeRecord]) -> list[str]:
    prov = ok[0].provenance if ok else Provenance()
    failed = [r for r in all_recs if r.status != OK]
    lines_out = [
        "# CommCP benchmark report",
        "",
        f"Backend(s): **{', '.join(m.backends(ok)) or 'none'}**. Records: {len(ok)} finished episodes, "
        f"{len(failed)} failed (latest record per run id) in `{RECORDS_FILE}`.",
        f"Code: {code_versions(ok)}, commcp_runtime "
        f"{_or(prov.commcp_runtime, '?')}; thresholds `{Path(_or(prov.thresholds, '')).name}` "
        f"sha256 `{_or(prov.thresholds_sha256, '')[:16]}…`.",
        *platform_line(ok),
        "",
    ]
    wall = [r.wall_s for r in ok]
    if wall:
        lines_out += [
            f"Per-episode wall time (processes started to result): mean {fmt(sum(wall) / len(wall), 1)} s, "
            f"max {fmt(max(wall), 1)} s.",
            "",
        ]
    for r in failed[:20]:
        lines_out.append(f"- failed: `{r.run_id}`: {r.error}")
    return lines_out


def platform_line(ok: list[EpisodeRecord]) -> list[str]:
    """The machines and library builds the episodes ran on (records before provenance had
    ``platform`` say nothing)."""
    seen = Counter(
        ", ".join(f"{k} {v}" for k, v in sorted(plat.items()) if k != "cpu_flags_sha256" and v)
        for r in ok
        if (plat := r.provenance.platform) is not None
    )
    if not seen:
        return []
    listed = "; ".join(f"{text} (× {n})" for text, n in seen.items())
    return [f"Machine: {listed}."]


def code_versions(ok: list[EpisodeRecord]) -> str:
    """Every git commit the episodes ran, with its episode count (a resumed run may span several)."""
    provs = [r.provenance for r in ok]
    counts = Counter((p.git or "?")[:12] for p in provs)
    dirty = sum(p.git_dirty == "yes" for p in provs)
    if len(counts) == 1:
        listed = f"git `{next(iter(counts))}`"
    else:
        listed = f"{len(counts)} git commits (" + ", ".join(f"`{c}` × {n}" for c, n in counts.items()) + ")"
    return f"{listed}, {dirty} episode(s) from a dirty tree"


def settings_lines(ok: list[EpisodeRecord], other_overrides: int) -> list[str]:
    """The non-default settings every reported episode ran with (and what was left out)."""
    changed = a.non_default_settings(ok[0]) if ok else []
    out = [
        f"Settings other than the defaults: {', '.join(f'`{c}`' for c in changed)}."
        if changed
        else "Settings: the defaults (besides each episode's method, scene, seed, rate and team size)."
    ]
    if other_overrides:
        out.append(
            f"{other_overrides} finished episode(s) run with other config overrides are left out of this report."
        )
    return [*out, ""]


def paired_section(groups: dict[str, list[EpisodeRecord]], base: str = "commcp") -> list[str]:
    """CommCP minus every other method on the (scene, seed) pairs both ran: mean ± SE."""
    if base not in groups:
        return ["(no CommCP episodes to compare with)"]
    values = (("SR@0.4", m.sr_of(0.4)), ("SR@0.8", m.sr_of(0.8)), ("final SR", m.final_sr_of), ("NTC", m.ntc_of))
    rows = [
        "| CommCP − method | pairs | " + " | ".join(name for name, _ in values) + " |",
        "|---|---:|" + "---:|" * len(values),
    ]
    for name, recs in groups.items():
        if name == base:
            continue
        diffs = [m.paired_difference(groups[base], recs, value) for _, value in values]
        cells = " | ".join(f"{d.mean:+.3f} ± {d.se:.3f}" if d.n > 1 else "–" for d in diffs)
        rows.append(f"| {name} | {diffs[0].n} | {cells} |")
    counts = [m.paired_difference(groups[base], recs, m.ntc_of).n for name, recs in groups.items() if name != base]
    return [
        "Paired differences (mean ± standard error over the (scene, seed) pairs; positive SR and "
        "negative NTC favour CommCP):",
        "",
        *rows,
        *a.small_sample_warning(min(counts, default=0)),
    ]


def seed_spread(groups: dict[str, list[EpisodeRecord]]) -> list[str]:
    """Per method, how much a scene's NTC and final SR vary over its seeds (0 for a deterministic method)."""
    rows = ["| method | scenes with ≥ 2 seeds | max NTC spread | max final-SR spread |", "|---|---:|---:|---:|"]
    for name, recs in groups.items():
        spread = m.seed_spread(recs)
        if spread is not None:
            rows.append(f"| {name} | {spread.scenes} | {spread.ntc:.3f} | {spread.final_sr:.3f} |")
    return ["Spread over seeds (max − min per scene):", "", *rows] if len(rows) > 2 else []


def commands(results_dir: Path) -> list[str]:
    path = results_dir / "commands.txt"
    if not path.exists():
        return []
    seen = list(dict.fromkeys(path.read_text().splitlines()))
    # RESULTS, not the path: the report is the same wherever its records are unpacked
    return ["## Commands", "", "```", *seen, "commcp eval report RESULTS", "```", ""]


def main_section(
    ok: list[EpisodeRecord], groups: dict[str, list[EpisodeRecord]], tours: list[EpisodeRecord], backend: str, out: Path
) -> list[str]:
    """The main setting's tables and SR figures (the oracle tour as one more row and curve)."""
    main_records = a.by_method([r for r in ok if a.variant(r) == ""])  # every seed, not only common pairs
    with_tour = {**groups, "oracle-tour": tours} if tours else groups
    return [
        "## Main setting (2 robots, 1 message/s)",
        "",
        *summary_table(with_tour),
        "",
        *qtype_table(groups),
        "",
        "Exploration stops (robots' coverage of their reachable floor; see `commcp_apps/evaluation/exploration.py`):",
        "",
        *exploration.stop_table(groups),
        "",
        *paired_section(groups),
        "",
        *message_effect_table(groups),
        "",
        *seed_spread(main_records),
        "",
        *sr_figures(with_tour, backend, out),
        "",
    ]


def write_report(results_dir: Path) -> Path:
    # In run-id order: the report is the same whatever order the episodes finished in.
    latest = sorted(RecordFile(results_dir / RECORDS_FILE).latest().values(), key=lambda r: r.run_id)
    ok, other_overrides = a.one_override_set(succeeded(latest))
    groups = a.main_setting(ok)
    backend = ", ".join(m.backends(ok)) or "none"
    like = next(iter(groups.values()), [])
    tours = a.tour_records(a.TourCache(results_dir / a.TOUR_CACHE).results(like), like)
    body = [
        *header(latest, ok),
        *settings_lines(ok, other_overrides),
        "## Definitions",
        "",
        DEFINITIONS,
        "",
        *claims.claims_table(ok, groups),
        "",
        *main_section(ok, groups, tours, backend, results_dir),
        "## Scene size",
        "",
        *size_section(groups, backend, results_dir),
        "",
        "## Upper bound: oracle tour",
        "",
        *oracle_section(groups, tours),
        "",
        "## Message-rate sweep",
        "",
        *rate_section(ok, backend, results_dir),
        "",
        "## Team size",
        "",
        *team_section(ok),
        "",
        *commands(results_dir),
    ]
    path = results_dir / "report.md"
    write_atomic(path, "\n".join(body) + "\n")
    return path
