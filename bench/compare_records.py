"""Two benchmark runs, episode by episode: which results changed, and the paired SR difference.

    python bench/compare_records.py BEFORE AFTER      # two `commcp eval run` results directories

Pairs the episodes of ``BEFORE/episodes.jsonl`` and ``AFTER/episodes.jsonl`` by (method,
scene, seed) (run ids carry a hash of the overrides, so a changed key changes them) and
compares each pair's result without its wall-clock fields (``wall_time_s``, a robot's
``events`` and ``rejoins``) and its run id. Prints the count of identical pairs, each changed pair with
the fields that changed, and per method and overall the paired difference AFTER - BEFORE
of the success rate with its Student-t 95 % interval over the pairs.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
from pathlib import Path
from typing import Any

from scipy import stats

Key = tuple[str, str, int]


def records(results: Path) -> dict[Key, dict[str, Any]]:
    out: dict[Key, dict[str, Any]] = {}
    for line in (results / "episodes.jsonl").read_text().splitlines():
        record = json.loads(line)
        if record.get("status") != "ok":
            continue
        r = record["result"]
        out[(r["method"], r["scene_id"], int(r["seed"]))] = r
    return out


def outcome(result: dict[str, Any]) -> dict[str, Any]:
    """The result without what depends on the wall clock or names the run."""
    kept = {k: v for k, v in result.items() if k not in ("wall_time_s", "run")}
    kept["robots"] = [{k: v for k, v in r.items() if k not in ("rejoins", "events")} for r in result["robots"]]
    return kept


def interval(diffs: list[float]) -> str:
    mean = statistics.fmean(diffs)
    if len(diffs) < 2:
        return f"{mean:+.3f} (n = 1)"
    half = stats.t.ppf(0.975, len(diffs) - 1) * statistics.stdev(diffs) / math.sqrt(len(diffs))
    return f"{mean:+.3f} ± {half:.3f} (n = {len(diffs)})"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("before", type=Path)
    p.add_argument("after", type=Path)
    args = p.parse_args()
    before, after = records(args.before), records(args.after)
    pairs = sorted(set(before) & set(after))
    if not pairs:
        raise SystemExit("error: no episode is in both runs")
    changed = [k for k in pairs if outcome(before[k]) != outcome(after[k])]
    print(f"{len(pairs)} paired episodes ({len(before)} before, {len(after)} after): "
          f"{len(pairs) - len(changed)} identical, {len(changed)} changed")  # fmt: skip
    for key in changed:
        fields = sorted(f for f in outcome(before[key]) if outcome(before[key])[f] != outcome(after[key]).get(f))
        sr = (before[key]["success_rate"], after[key]["success_rate"])
        print(f"  {key[0]} {key[1]} seed {key[2]}: SR {sr[0]:.2f} -> {sr[1]:.2f}; changed: {', '.join(fields)}")
    print("\n| method | pairs | SR before | SR after | paired difference (after - before), 95 % t |")
    print("|---|---|---|---|---|")
    for method in [*sorted({k[0] for k in pairs}), "all"]:
        keys = [k for k in pairs if method in (k[0], "all")]
        sr_b = [before[k]["success_rate"] for k in keys]
        sr_a = [after[k]["success_rate"] for k in keys]
        diffs = [a - b for a, b in zip(sr_a, sr_b, strict=True)]
        row = f"| {method} | {len(keys)} | {statistics.fmean(sr_b):.3f} | {statistics.fmean(sr_a):.3f}"
        print(f"{row} | {interval(diffs)} |")


if __name__ == "__main__":
    main()
