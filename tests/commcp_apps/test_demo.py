"""The demo says what its LLM's judgments are worth; counts read as English."""

from __future__ import annotations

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
