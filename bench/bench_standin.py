"""Reliability of the oracle backend's simulated VLM and LLM on realistic queries.

Usage: python bench/bench_standin.py [--data data/mmeqa] [--scenes 10] [--poses 40] [--seed 0]
                                     [--bins 10] [--out DIR]

VLM answer role: for the first ``--scenes`` test scenes, ``--poses`` random poses on the
free cells of the sim's navigation grid (random heading), each rendered by the sim's
sensors (320x240, hfov 120°, 1.5 m high, tilted −30°; objects of at least 0.1 % of the
image), and every question of the scene asked about every view with the agents' answer
context. Only queries whose evidence is in view count (the others get a uniform report
and are counted apart). LLM relevance role: every calibration pair of
``DATA/calibration/pairs.json`` asked as an ``object_relevance`` query, once per named
profile of the stand-in.

Prints, per role (and question type / profile): accuracy, mean confidence, expected
calibration error (equal-width bins), the reliability bins (count, mean confidence,
accuracy) and, for the relevance role, the confusion matrix (true option × argmax) and the
mean probability of the true option for A and B pairs. With ``--out DIR`` also writes
DIR/README.md (the same tables, the command, the timing) and DIR/reliability.png.
Timing is wall-clock and CPU seconds of this process per stage (the CPU seconds hardly
depend on other load on the machine).
"""

from __future__ import annotations

import argparse
import itertools
import os
import sys
import time
from collections import Counter
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from commcp_apps.evaluation.plots import reliability_diagram
from commcp_apps.evaluation.reliability import (
    Reliability,
    bins_table,
    cluster_bootstrap,
    fmt,
    reliability,
    summary_table,
)
from commcp_apps.evaluation.standin_probe import (
    AnswerProbe,
    AnswerQuery,
    RelevanceQuery,
    confusion,
    free_poses,
    mean_true_probability,
    probe_relevance,
    probe_views,
)
from commcp_runtime.config import AgentConfig, CameraConfig
from commcp_runtime.schema import LETTERS
from commcp_runtime.schema.messages import QUESTION_TYPES
from inference_worker.backends.oracle import OracleBackend
from inference_worker.backends.standin import PROFILES
from sim_host.benchmark.calibration import CalibrationPair, load_pairs
from sim_host.benchmark.files import load_questions
from sim_host.navigation import NavGrid
from sim_host.sensors import Sensors, camera_of
from sim_host.world.io import load_scene

ROOT = Path(__file__).resolve().parent.parent
TITLE = "Reliability of the oracle backend (simulated VLM/LLM)"
QUALITY_EDGES = (0.0, 0.2, 0.4, 0.6, 0.8, 0.95, 1.0 + 1e-9)


@dataclass
class Timer:
    """Wall-clock and CPU seconds per named stage."""

    wall: dict[str, float] = field(default_factory=dict)
    cpu: dict[str, float] = field(default_factory=dict)

    @contextmanager
    def stage(self, name: str) -> Iterator[None]:
        w, c = time.perf_counter(), time.process_time()
        try:
            yield
        finally:
            self.wall[name] = self.wall.get(name, 0.0) + time.perf_counter() - w
            self.cpu[name] = self.cpu.get(name, 0.0) + time.process_time() - c

    def table(self) -> str:
        lines = ["| stage | wall s | CPU s |", "|---|---:|---:|"]
        lines += [f"| {name} | {self.wall[name]:.2f} | {self.cpu[name]:.2f} |" for name in self.wall]
        lines.append(f"| total | {sum(self.wall.values()):.2f} | {sum(self.cpu.values()):.2f} |")
        return "\n".join(lines)


def rel_of(queries: list[AnswerQuery] | list[RelevanceQuery], bins: int) -> Reliability:
    return reliability([q.confidence for q in queries], [q.correct for q in queries], bins)


def measure_answers(
    data: Path, scenes: int, poses: int, seed: int, timer: Timer
) -> tuple[AnswerProbe, int, dict[tuple[str, str], str]]:
    """The answer probe over the first ``scenes`` test scenes; also the number of questions
    and the correct choice of every existence question (by scene id and qid)."""
    backend = OracleBackend("oracle")
    total = AnswerProbe()
    n_questions = 0
    existence: dict[tuple[str, str], str] = {}
    for i in range(scenes):
        path = data / "test" / f"scene_{i:03d}.json"
        with timer.stage("load scenes, questions, nav grids, renderers"):
            scene = load_scene(path)
            questions = load_questions(path.with_name(f"scene_{i:03d}.questions.json"))
            nav = NavGrid.from_scene(scene)
            sensors = Sensors(scene, camera_of(CameraConfig()))
        n_questions += len(questions)
        existence.update(
            {(scene.scene_id, q.qid): q.choices[q.letters.index(a)] for q, a in questions if q.qtype == "existence"}
        )
        with timer.stage(f"render {scenes * poses} views (sim sensors)"):
            views = [sensors.sense(p).visible for p in free_poses(nav, np.random.default_rng([seed, i]), poses)]
        with timer.stage("VLM answer queries (oracle)"):
            pixels = sensors.camera.width * sensors.camera.height
            total.extend(probe_views(backend, scene, questions, views, pixels))
        sys.stderr.write(
            f"[bench_standin] scene {i + 1}/{scenes} {scene.scene_id}: "
            f"{len(total.queries)} answer queries with evidence in view so far\n"
        )
    return total, n_questions, existence


def quality_table(queries: list[AnswerQuery]) -> str:
    lines = [
        "| evidence quality | n | accuracy | mean confidence | evidence supports the correct letter |",
        "|---|---:|---:|---:|---:|",
    ]
    for lo, hi in itertools.pairwise(QUALITY_EDGES):
        sel = [q for q in queries if lo <= q.quality < hi]
        if not sel:
            continue
        acc = np.mean([q.correct for q in sel])
        conf = np.mean([q.confidence for q in sel])
        right = np.mean([q.supported == q.answer for q in sel])
        lines.append(f"| {lo:.2f}–{min(hi, 1.0):.2f} | {len(sel)} | {acc:.3f} | {conf:.3f} | {right:.3f} |")
    return "\n".join(lines)


def qtype_table(probe: AnswerProbe, bins: int) -> str:
    lines = [
        "| question type | in view | questions | accuracy (90% CI) | mean confidence | ECE | "
        "evidence right | not in view | value off the choices |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for qtype in (*QUESTION_TYPES, "all"):
        sel = [q for q in probe.queries if qtype in ("all", q.qtype)]
        rel = rel_of(sel, bins)
        acc_ci = cluster_bootstrap([q.correct for q in sel], [(q.scene_id, q.qid) for q in sel])
        right = fmt(float(np.mean([q.supported == q.answer for q in sel]))) if sel else "-"
        absent = sum(probe.not_in_view.values()) if qtype == "all" else probe.not_in_view[qtype]
        off = sum(probe.off_choices.values()) if qtype == "all" else probe.off_choices[qtype]
        groups = len({(q.scene_id, q.qid) for q in sel})
        lines.append(
            f"| {qtype} | {rel.n} | {groups} | {fmt(rel.accuracy)} ({acc_ci}) | {fmt(rel.confidence)} | "
            f"{fmt(rel.ece)} | {right} | {absent} | {off} |"
        )
    return "\n".join(lines)


def evidence_table(queries: list[AnswerQuery], bins: int) -> str:
    """Queries split by whether the evidence in view supports the correct value."""
    lines = ["| question type | evidence | n | accuracy | mean confidence | ECE |", "|---|---|---:|---:|---:|---:|"]
    for qtype in (*QUESTION_TYPES, "all"):
        for label, right in (("right", True), ("wrong", False)):
            sel = [q for q in queries if qtype in ("all", q.qtype) and (q.supported == q.answer) == right]
            if sel:
                rel = rel_of(sel, bins)
                lines.append(
                    f"| {qtype} | {label} | {rel.n} | {fmt(rel.accuracy)} | {fmt(rel.confidence)} | {fmt(rel.ece)} |"
                )
    return "\n".join(lines)


def existence_table(probe: AnswerProbe, questions: dict[tuple[str, str], str]) -> str:
    """Existence questions split by their correct answer (Yes: the target is in the room)."""
    lines = [
        "| correct answer | questions | in-view queries | accuracy | mean confidence |",
        "|---|---:|---:|---:|---:|",
    ]
    for answer in ("Yes", "No"):
        sel = [q for q in probe.queries if q.qtype == "existence" and questions[(q.scene_id, q.qid)] == answer]
        n_q = sum(1 for v in questions.values() if v == answer)
        acc = fmt(float(np.mean([q.correct for q in sel]))) if sel else "-"
        conf = fmt(float(np.mean([q.confidence for q in sel]))) if sel else "-"
        lines.append(f"| {answer} | {n_q} | {len(sel)} | {acc} | {conf} |")
    return "\n".join(lines)


def commit_table(queries: list[AnswerQuery], eps2: float) -> str:
    """The answers an agent would accept from one view: Ans x Rel > 1 - eps2."""
    lines = [
        f"| question type | accepted (Ans x Rel > {1 - eps2:.2f}) | share of the in-view queries | "
        "accuracy of the accepted | top >= 0.9 alone: n | accuracy |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for qtype in (*QUESTION_TYPES, "all"):
        sel = [q for q in queries if qtype in ("all", q.qtype)]
        kept = [q for q in sel if q.committed(eps2)]
        high = [q for q in sel if q.confidence >= 0.9]
        acc = fmt(float(np.mean([q.correct for q in kept]))) if kept else "-"
        acc_high = fmt(float(np.mean([q.correct for q in high]))) if high else "-"
        share = fmt(len(kept) / len(sel)) if sel else "-"
        lines.append(f"| {qtype} | {len(kept)} | {share} | {acc} | {len(high)} | {acc_high} |")
    return "\n".join(lines)


def confusion_table(queries: list[RelevanceQuery]) -> str:
    table = confusion(queries)
    lines = ["| true \\ argmax | " + " | ".join(LETTERS) + " | n |", "|---|" + "---:|" * (len(LETTERS) + 1)]
    for t in LETTERS:
        row = table[t]
        lines.append(f"| {t} | " + " | ".join(str(row[p]) for p in LETTERS) + f" | {sum(row.values())} |")
    return "\n".join(lines)


def relevance_summary(results: dict[str, list[RelevanceQuery]], bins: int) -> str:
    lines = [
        "| profile | n | accuracy (90% CI) | accuracy, distinct pairs | mean confidence | ECE | "
        "mean P(true) A pairs | mean P(true) B pairs | C judged B |",
        "|---|" + "---:|" * 8,
    ]
    for name, queries in results.items():
        rel = rel_of(queries, bins)
        acc_ci = cluster_bootstrap([q.correct for q in queries], [(q.observed, q.target) for q in queries])
        distinct = float(np.mean(list({(q.observed, q.target): q.correct for q in queries}.values())))
        c_pairs = [q for q in queries if q.label == "C"]
        c_as_b = sum(q.top == "B" for q in c_pairs) / max(len(c_pairs), 1)
        lines.append(
            f"| {name} | {rel.n} | {fmt(rel.accuracy)} ({acc_ci}) | {fmt(distinct)} | "
            f"{fmt(rel.confidence)} | {fmt(rel.ece)} | {fmt(mean_true_probability(queries, 'A'))} | "
            f"{fmt(mean_true_probability(queries, 'B'))} | {c_as_b:.3f} |"
        )
    return "\n".join(lines)


def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", default=str(ROOT / "data" / "mmeqa"), help="benchmark directory")
    parser.add_argument("--scenes", type=int, default=10, help="test scenes (the first N)")
    parser.add_argument("--poses", type=int, default=40, help="random poses rendered per scene")
    parser.add_argument("--seed", type=int, default=0, help="seed of the poses")
    parser.add_argument("--bins", type=int, default=10, help="equal-width confidence bins")
    parser.add_argument("--out", help="write README.md and reliability.png here")
    return parser.parse_args()


def answer_sections(
    args: argparse.Namespace,
    probe: AnswerProbe,
    n_questions: int,
    existence: dict[tuple[str, str], str],
    answers: Reliability,
) -> list[str]:
    """The report's VLM answer role (``answers``: the reliability of all its queries)."""
    eps2 = AgentConfig().eps2
    return [
        "## VLM answer role",
        f"{args.scenes} test scenes ({n_questions} questions), {probe.frames} rendered views, {probe.asked} "
        f"answer queries: {len(probe.queries)} with the evidence in view (kept), "
        f"{sum(probe.not_in_view.values())} without (uniform report), {sum(probe.off_choices.values())} where "
        "the view supports a value that is none of the choices (uniform report). Correct: the top letter is "
        "the question's correct letter. *Evidence right*: the view supports the correct value (a partial view "
        "of a counting question counts too few).",
        qtype_table(probe, args.bins),
        "*Questions*: distinct questions among the kept queries. Every view of one question's evidence shares "
        "the stand-in's noise draw (it is seeded by the content), so the question, not the query, is the "
        "independent unit: the 90% intervals of the accuracy resample whole questions (percentile bootstrap, 400 "
        "resamples). The ECE of a few hundred questions has a sampling error of a few hundredths too (and a "
        "positive bias: even a calibrated model shows some ECE on a finite sample).",
        "Split by whether the evidence in view supports the correct value:",
        evidence_table(probe.queries, args.bins),
        "Existence questions by their correct answer:",
        existence_table(probe, existence),
        "The answers an agent would accept from this one view (its rule: answer probability x view "
        f"relevance > 1 - eps2, eps2 = {eps2}), and the queries with top probability >= 0.9:",
        commit_table(probe.queries, eps2),
        "Reliability bins (all question types):",
        bins_table({"VLM answer": answers}),
        "By evidence quality (the simulated VLM's sighting quality):",
        quality_table(probe.queries),
    ]


def relevance_sections(
    pairs: list[CalibrationPair], relevance: dict[str, list[RelevanceQuery]], bins: int
) -> list[str]:
    """The report's LLM relevance role: summary, reliability bins and a confusion matrix per profile."""
    distinct = len({(p.observed_category, p.target_category) for p in pairs})
    counts = Counter(p.option for p in pairs)
    distinct_by = Counter(o for o, _, _ in {(p.option, p.observed_category, p.target_category) for p in pairs})
    sections = [
        "## LLM relevance role",
        f"{len(pairs)} calibration pairs ({', '.join(f'{k}: {counts[k]}' for k in LETTERS)}); {distinct} distinct "
        f"(observed, target) category pairs ({', '.join(f'{k}: {distinct_by[k]}' for k in LETTERS)}). The "
        "stand-in judges one category pair alike wherever it is, so the intervals resample category pairs, and "
        "*accuracy, distinct pairs* counts each category pair once.",
        relevance_summary(relevance, bins),
        "Reliability bins per profile:",
        bins_table({n: rel_of(q, bins) for n, q in relevance.items()}),
    ]
    for name, queries in relevance.items():
        sections += [
            f"Confusion matrix, profile `{name}` (rows: true option, columns: argmax):",
            confusion_table(queries),
        ]
    return sections


def write_report(out: Path, text: str, series: dict[str, Reliability], subtitle: str) -> None:
    """DIR/README.md (``text`` with the diagram on top) and DIR/reliability.png."""
    out.mkdir(parents=True, exist_ok=True)
    png = reliability_diagram(series, f"{TITLE}\n{subtitle}", out / "reliability.png")
    (out / "README.md").write_text(
        text.replace(f"# {TITLE}\n\n", f"# {TITLE}\n\n![reliability diagram]({png.name})\n\n", 1), encoding="utf-8"
    )
    print(f"wrote {out / 'README.md'} and {png}")


def main() -> None:
    args = parse_args()
    data = Path(args.data)
    command = "python bench/bench_standin.py " + " ".join(sys.argv[1:])
    load = os.getloadavg()[0]
    print(f"cpus={os.cpu_count()} load={load:.2f}")
    timer = Timer()
    probe, n_questions, existence = measure_answers(data, args.scenes, args.poses, args.seed, timer)
    with timer.stage("load calibration pairs"):
        pairs = load_pairs(data / "calibration" / "pairs.json")
    relevance: dict[str, list[RelevanceQuery]] = {}
    with timer.stage(f"LLM relevance queries ({len(PROFILES)} profiles)"):
        for name in PROFILES:
            relevance[name] = probe_relevance(OracleBackend(name), pairs)

    answers = rel_of(probe.queries, args.bins)
    series = {"VLM answer": answers, **{f"LLM relevance, {n}": rel_of(q, args.bins) for n, q in relevance.items()}}
    sections = [
        f"# {TITLE}",
        "Everything here is the simulated model of the `oracle` backend, not a real VLM or LLM.",
        f"Command: `{command}`",
        *answer_sections(args, probe, n_questions, existence, answers),
        *relevance_sections(pairs, relevance, args.bins),
        "## Overview",
        summary_table(series, "role / profile"),
        f"## Timing\n\n{os.cpu_count()} CPUs, load average {load:.2f} at the start.",
        timer.table(),
    ]
    text = "\n\n".join(sections) + "\n"
    print(text)
    if args.out:
        subtitle = f"{args.scenes} test scenes x {args.poses} poses; {len(pairs)} calibration pairs"
        write_report(Path(args.out), text, series, subtitle)


if __name__ == "__main__":
    main()
