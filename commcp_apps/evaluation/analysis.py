"""The report's record selections: main setting, message-rate sweep, team size, oracle tour; the
small-sample warning."""

from __future__ import annotations

import json
import re
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from commcp_apps.evaluation import metrics as m
from commcp_apps.evaluation.records import OK, EpisodeRecord
from commcp_runtime.config import load_config
from commcp_runtime.config.help import key_docs
from commcp_runtime.files import write_atomic
from commcp_runtime.schema import METHODS

METHOD_ORDER = METHODS  # the schema's order: the method, its ablations, then the baselines
TOUR_CACHE = "oracle_tour.json"


_OVERRIDES_TAG = re.compile(r"-x[0-9a-f]{8}$")
# Keys every episode sets itself, or that the run-id variant already names.
_PER_EPISODE = ("run", "seed", "agent.method", "scene.", "output.", "bus.", "robots.count", "time.message_rate")
# The viewer's settings change no result (pacing only delays observations already decided;
# the rates bound what is drawn), so a report does not list them, nor change when their
# defaults do (rerun.pace went 5 -> 2.5 after the benchmark of record ran).
_NO_EFFECT = ("rerun.",)


def _suffix(rec: EpisodeRecord) -> str:
    return rec.run_id.partition(f"-s{m.seed_of(rec)}")[2]


def overrides_tag(rec: EpisodeRecord) -> str:
    """The run id's ``-x<hash>`` of an invocation's other config overrides ("" for none)."""
    found = _OVERRIDES_TAG.search(_suffix(rec))
    return found.group(0) if found else ""


def variant(rec: EpisodeRecord) -> str:
    """What follows ``-s<seed>`` in the run id, less the overrides tag: "" for the main
    setting, ``-mr0.5``, ``-n3``..."""
    return _OVERRIDES_TAG.sub("", _suffix(rec))


def one_override_set(records: Sequence[EpisodeRecord]) -> tuple[list[EpisodeRecord], int]:
    """The records of the most common overrides tag (a report compares like with like) and
    how many records with other overrides were left out."""
    counts = Counter(overrides_tag(r) for r in records)
    if not counts:
        return [], 0
    tag = max(counts, key=lambda t: (counts[t], t == ""))
    kept = [r for r in records if overrides_tag(r) == tag]
    return kept, len(records) - len(kept)


def _flat(data: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in data.items():
        if isinstance(value, dict):
            out.update(_flat(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


def non_default_settings(rec: EpisodeRecord) -> list[str]:
    """``key=value`` for every setting of the record's config that differs from the defaults,
    leaving out what each episode sets itself (seed, method, scene, rate, team size) and the
    viewer's settings, which change no result."""
    defaults = {d.key: d.value for d in key_docs()}  # every kind's keys (scene sources, model backends)
    used = _flat(rec.config.data)
    return [
        f"{k}={v}"
        for k, v in sorted(used.items())
        if defaults.get(k) != v and not _matches(k, _PER_EPISODE + _NO_EFFECT)
    ]


def _matches(key: str, patterns: tuple[str, ...]) -> bool:
    """``key`` is one of ``patterns``, or under one of them that ends with a dot."""
    return any(key == p or (p.endswith(".") and key.startswith(p)) for p in patterns)


def ordered(methods: Sequence[str]) -> list[str]:
    return sorted(methods, key=lambda name: (METHOD_ORDER.index(name) if name in METHOD_ORDER else 99, name))


def by_method(records: Sequence[EpisodeRecord]) -> dict[str, list[EpisodeRecord]]:
    groups = m.group(records, m.method_of)
    return {name: groups[name] for name in ordered(list(groups))}


def on_common_pairs(groups: dict[str, list[EpisodeRecord]]) -> dict[str, list[EpisodeRecord]]:
    """Every group cut to the (scene, seed) pairs all groups ran (partial benches stay fair)."""
    pairs = m.common_pairs(groups.values())
    return {name: m.restrict(recs, pairs) for name, recs in groups.items()}


def _mostly_complete(groups: dict[str, list[EpisodeRecord]]) -> dict[str, list[EpisodeRecord]]:
    """Groups with at least half the pairs of the largest (a rate still running is left out)."""
    most = max((len({m.pair_key(r) for r in v}) for v in groups.values()), default=0)
    return {k: v for k, v in groups.items() if 2 * len({m.pair_key(r) for r in v}) >= most}


def main_setting(records: Sequence[EpisodeRecord]) -> dict[str, list[EpisodeRecord]]:
    return on_common_pairs(by_method([r for r in records if variant(r) == ""]))


def rate_sweep(records: Sequence[EpisodeRecord]) -> dict[str, dict[float, list[EpisodeRecord]]]:
    """Per method with any non-default rate: records per message rate, on common pairs."""
    two = [r for r in records if m.robots_of(r) == 2 and (variant(r) == "" or variant(r).startswith("-mr"))]
    swept = {m.method_of(r) for r in two if m.rate_of(r) != 1.0}
    out: dict[str, dict[float, list[EpisodeRecord]]] = {}
    for name in ordered(list(swept)):
        groups = m.group([r for r in two if m.method_of(r) == name], m.rate_of)
        swept_groups = _mostly_complete({str(k): v for k, v in groups.items() if k != 1.0})
        cut = on_common_pairs({**swept_groups, **({"1.0": groups[1.0]} if 1.0 in groups else {})})
        out[name] = {float(k): cut[k] for k in sorted(cut, key=float)}
    return out


def team_sizes(records: Sequence[EpisodeRecord]) -> dict[str, dict[int, list[EpisodeRecord]]]:
    """Per method run with another team size: records per robot count, on common pairs."""
    base = [r for r in records if variant(r) in ("", f"-n{m.robots_of(r)}") and m.rate_of(r) == 1.0]
    other = {m.method_of(r) for r in base if m.robots_of(r) != 2}
    out: dict[str, dict[int, list[EpisodeRecord]]] = {}
    for name in ordered(list(other)):
        groups = m.group([r for r in base if m.method_of(r) == name], m.robots_of)
        cut = on_common_pairs({str(k): v for k, v in groups.items()})
        out[name] = {int(k): cut[k] for k in sorted(cut, key=int)}
    return out


@dataclass
class TourCache:
    """Oracle-tour results per (scene, seed, robots), kept in the results directory."""

    path: Path

    def results(self, records: Sequence[EpisodeRecord]) -> list[dict[str, Any]]:
        cache: dict[str, dict[str, Any]] = json.loads(self.path.read_text()) if self.path.exists() else {}
        out, changed = [], False
        for rec in records:
            key = f"{m.scene_of(rec)}|{m.seed_of(rec)}|{m.robots_of(rec)}"
            if key not in cache:
                cache[key], changed = _tour(rec), True
            out.append(cache[key])
        if changed:
            write_atomic(self.path, json.dumps(cache, indent=0, sort_keys=True))
        return out


# The settings an oracle tour depends on, as recorded.
_TOUR_KEYS = (
    "scene.path",
    "seed",
    "robots.count",
    "robots.questions_per_robot",
    "time.speed",
    "time.t_max",
    "time.t_max_per_sqrt_m2",
)


def _tour(rec: EpisodeRecord) -> dict[str, Any]:
    from commcp_apps.evaluation.oracle_tour import oracle_result
    from commcp_apps.evaluation.plan import scene_source

    source = scene_source(str(rec.config.setting("scene.path")))
    return oracle_result(
        load_config(None, [f"scene.source={source}", *(f"{k}={rec.config.setting(k)}" for k in _TOUR_KEYS)])
    )


def tour_records(tours: Sequence[dict[str, Any]], like: Sequence[EpisodeRecord]) -> list[EpisodeRecord]:
    """Oracle-tour results wrapped as records (same scene/seed keys as ``like``)."""
    return [
        EpisodeRecord(f"oracle-{r.run_id}", OK, config=r.config, provenance=r.provenance, result=t)
        for t, r in zip(tours, like, strict=True)
    ]


SMALL_SAMPLE = 10


def small_sample_warning(n: int) -> list[str]:
    """A warning under a comparison of fewer than ``SMALL_SAMPLE`` pairs (none otherwise)."""
    if n >= SMALL_SAMPLE:
        return []
    width = f"± {m.t95(n):.2f} standard errors" if n >= 2 else "undefined"
    return [
        "",
        f"**Small sample: {n} pair(s), fewer than {SMALL_SAMPLE}.** A standard error over so few pairs is "
        f"itself uncertain (a 0.000 may only mean the pairs agreed), and the 95 % interval is {width}: "
        "read no difference from this table; run more scenes or seeds.",
    ]
