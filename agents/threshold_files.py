"""Where an agent's conformal thresholds live and how they are loaded (``conformal.thresholds``,
or ``agents/thresholds/<model>[-direct][-<prompt order>].json``)."""

from __future__ import annotations

import logging
from pathlib import Path

from agents.conformal import Thresholds
from agents.methods import Method
from commcp_runtime import keys
from commcp_runtime.config import RunConfig
from commcp_runtime.errors import CommCPError

log = logging.getLogger("agent")

THRESHOLDS_DIR = Path(__file__).resolve().parent / "thresholds"


def thresholds_path(cfg: RunConfig) -> Path:
    if cfg.conformal.thresholds:
        return Path(cfg.conformal.thresholds)
    mode = "-direct" if cfg.agent.skip_analysis else ""  # one-stage reasoning has its own scores
    mode += "" if cfg.agent.relevance_prompt == "paper" else f"-{cfg.agent.relevance_prompt}"  # so has each order
    return THRESHOLDS_DIR / f"{keys.model_chunk(cfg.models.llm.name)}{mode}.json"


def load_thresholds(cfg: RunConfig, m: Method) -> Thresholds | None:
    if not m.needs_thresholds:
        return None
    path = thresholds_path(cfg)
    if not path.exists():
        raise CommCPError(
            f"method {m.name} needs conformal thresholds for model {cfg.models.llm.name!r}, and {path} does not "
            f"exist. Make one with: commcp calibrate --models.llm.name={cfg.models.llm.name} "
            f"--models.llm.backend={cfg.models.llm.backend} --agent.skip_analysis={cfg.agent.skip_analysis} "
            f"--agent.relevance_prompt={cfg.agent.relevance_prompt} "
            f"--out {path}"
        )
    th = Thresholds.load(path)
    warn_mismatch(path, th, cfg)
    log.info(
        "conformal thresholds A >= %.3f (eps1_a %.2f, n %d), B >= %.3f (eps1_b %.2f, n %d) from %s",
        th.a,
        th.eps1_a,
        th.n_a,
        th.b,
        th.eps1_b,
        th.n_b,
        path.name,
    )
    return th


def warn_mismatch(path: Path, th: Thresholds, cfg: RunConfig) -> None:
    """Log a warning for each way the file's calibration differs from the run's configuration."""
    if th.model != cfg.models.llm.name:
        log.warning("thresholds in %s were calibrated for %r, the LLM is %r", path, th.model, cfg.models.llm.name)
    if (th.eps1_a, th.eps1_b) != (cfg.conformal.eps1_a, cfg.conformal.eps1_b):
        log.warning(
            "thresholds in %s were calibrated at eps1_a %g, eps1_b %g; the config asks for %g, %g "
            "(re-run `commcp calibrate` to match)",
            path,
            th.eps1_a,
            th.eps1_b,
            cfg.conformal.eps1_a,
            cfg.conformal.eps1_b,
        )
    if th.temperature != cfg.agent.llm_temperature:
        log.warning(
            "thresholds in %s were calibrated on probabilities at temperature %g; the LLM's is %g "
            "(re-run `commcp calibrate` to match)",
            path,
            th.temperature,
            cfg.agent.llm_temperature,
        )
