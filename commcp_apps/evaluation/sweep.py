"""``commcp eval run RESULTS --sweep llm``: the same bench once per level of a swept setting.

The ``llm`` sweep varies the oracle stand-in's LLM profile (how reliable and how well
calibrated its relevance judgments are) through ``models.llm.name``. Each level is an
ordinary bench run into ``RESULTS/<level>/`` with the extra override ``<key>=<level>``, so
each level resumes on its own (finished episodes are skipped). ``{level}`` in any other
override's value becomes the level's name (e.g. ``--conformal.thresholds=th/{level}.json``).
The report side is :mod:`commcp_apps.evaluation.sweep_report`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from commcp_apps.evaluation.plan import Episode
from commcp_runtime.config import RunConfig, load_config
from commcp_runtime.errors import CommCPError

LLM_LEVELS = ("oracle-llm-weak", "oracle", "oracle-llm-strong", "oracle-llm-overconfident")
# Sweep name -> (the config key it sets per level, the levels in order).
SWEEPS: dict[str, tuple[str, tuple[str, ...]]] = {"llm": ("models.llm.name", LLM_LEVELS)}
SWEEP_METHODS = "commcp,no-cp,com-control"
PLACEHOLDER = "{level}"
# Overrides that change what calibration measures (repeated in the calibrate command).
_CALIBRATION_KEYS = ("models.llm.", "agent.skip_analysis", "agent.relevance_prompt", "conformal.eps1")


@dataclass(frozen=True)
class Level:
    name: str
    results_dir: Path
    overrides: tuple[str, ...]  # the invocation's overrides, then the level's own


def sweep_levels(kind: str, results_dir: Path, overrides: Sequence[str]) -> list[Level]:
    """The levels of sweep ``kind`` in order, each with its directory and overrides."""
    if kind not in SWEEPS:
        raise CommCPError(f"unknown sweep {kind!r}; known: {', '.join(SWEEPS)}")
    key, values = SWEEPS[kind]
    if any(o.partition("=")[0] == key for o in overrides):
        raise CommCPError(f"--sweep {kind} sets {key} per level; drop --{key}")
    return [Level(v, results_dir / v, (*(o.replace(PLACEHOLDER, v) for o in overrides), f"{key}={v}")) for v in values]


def shared_file_note(overrides: Sequence[str]) -> str:
    """A warning when one thresholds file would serve every level ("" otherwise)."""
    for item in overrides:
        key, _, value = item.partition("=")
        if key == "conformal.thresholds" and value and PLACEHOLDER not in value:
            return (
                f"[bench] note: every level uses the thresholds file {value}; put {PLACEHOLDER} in "
                "--conformal.thresholds for one file per level"
            )
    return ""


def check_levels(levels: Sequence[Level], methods: Sequence[str], data: Path) -> None:
    """Fail before anything runs: a level off the oracle backend, or without its thresholds file."""
    from agents.methods import method

    configs = [load_config(None, list(level.overrides)) for level in levels]
    for cfg in configs:
        if cfg.models.llm.backend != "oracle":
            raise CommCPError(
                f"the llm sweep varies the oracle stand-in's profiles; models.llm.backend is "
                f"{cfg.models.llm.backend!r}, not 'oracle'"
            )
    if not any(method(name).needs_thresholds for name in methods):
        return
    missing = [
        calibrate_command(cfg, level, data)
        for cfg, level in zip(configs, levels, strict=True)
        if not threshold_file(cfg).exists()
    ]
    if missing:
        raise CommCPError(
            f"{len(missing)} level(s) have no conformal thresholds file; make them first with: " + "; ".join(missing)
        )


def threshold_file(cfg: RunConfig) -> Path:
    from agents.threshold_files import thresholds_path

    return thresholds_path(cfg)


def calibrate_command(cfg: RunConfig, level: Level, data: Path) -> str:
    """The ``commcp calibrate`` invocation that writes this level's thresholds file."""
    extra = [f"--{o}" for o in level.overrides if o.startswith(_CALIBRATION_KEYS)]
    out = f" --out {threshold_file(cfg)}" if cfg.conformal.thresholds else ""
    return f"commcp calibrate --data {data} {' '.join(extra)}{out}"


def run_levels(
    levels: Sequence[Level], plans: Sequence[list[Episode]], run_level: Callable[[Level, list[Episode]], int]
) -> int:
    """Run every level in order; an interrupted level (130) stops the sweep; else the worst code."""
    worst = 0
    for i, (level, plan) in enumerate(zip(levels, plans, strict=True), 1):
        print(f"[bench] sweep level {i}/{len(levels)} starts: {level.name} ({level.overrides[-1]})", flush=True)
        code = run_level(level, plan)
        if code == 130:
            return code
        worst = max(worst, code)
    return worst
