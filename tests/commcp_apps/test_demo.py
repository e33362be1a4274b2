"""The demo says what its LLM's judgments are worth; counts read as English; `commcp up` is
quiet unless -v."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from commcp_apps.up import DEMO_DEFAULTS, demo_banner
from commcp_runtime.config import load_config
from commcp_runtime.wording import counted
from tests.conftest import ROOT


def test_the_banner_states_smollm2s_measured_accuracy_and_the_way_to_a_larger_model() -> None:
    text = demo_banner(load_config(None, list(DEMO_DEFAULTS)))
    assert "accuracy 0.285" in text and "GPU host" in text and "--oracle-llm" in text
    measured = (ROOT / "docs/standin/smollm2-pairs.md").read_text()
    assert "| transformers:smollm2 | 200 | 0.285 |" in measured  # the figure the banner cites
    oracle = demo_banner(load_config(None, [*DEMO_DEFAULTS, "models.llm.name=oracle", "models.llm.backend=oracle"]))
    assert "0.285" not in oracle and "oracle:oracle" in oracle


def test_counts_agree_with_their_nouns() -> None:
    assert [counted(n, "answer") for n in (0, 1, 2)] == ["0 answers", "1 answer", "2 answers"]
    assert counted(1, "step") == "1 step" and counted(3, "box", "boxes") == "3 boxes"


def test_a_quiet_run_lowers_only_the_agents_log_level() -> None:
    from commcp_apps.cli import build_parser
    from commcp_apps.up import process_specs

    cfg = load_config(None, ["robots.count=2"])
    quiet = {s.name: s for s in process_specs(cfg, "unixsock-stream/x/hub.sock", quiet=True)}
    loud = {s.name: s for s in process_specs(cfg, "unixsock-stream/x/hub.sock")}
    assert "--log-level=WARNING" in quiet["r0"].argv and "--log-level=WARNING" not in loud["r0"].argv
    assert "--log-level=WARNING" not in quiet["sim"].argv  # the results table is the sim's
    assert quiet["worker-oracle"].env.get("TQDM_DISABLE") == "1" and not loud["worker-oracle"].env
    assert build_parser().parse_args(["up", "-v"]).verbose and not build_parser().parse_args(["up"]).verbose


@pytest.mark.slow
def test_up_prints_at_most_40_lines_without_v(tmp_path: Path) -> None:
    done = subprocess.run(
        [sys.executable, "-m", "commcp_apps", "up", "--robots", "2"],
        cwd=tmp_path, capture_output=True, text=True, timeout=600, check=False,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    )  # fmt: skip
    out = (done.stdout + done.stderr).splitlines()
    assert done.returncode == 0, "\n".join(out[-30:])
    assert len(out) <= 40, "\n".join(out)
    assert any("own questions answered" in line for line in out)  # the progress lines
    assert any("SR " in line and "completion" in line for line in out)  # the results
    assert not any(" step " in line and "frontier" in line for line in out)  # no per-step lines
