"""agent.relevance_prompt: the paper's relevance choice prompt, or the same sentences request first."""

from __future__ import annotations

import asyncio
import re

import pytest

from agents.communication import PartnerRequest, RelevanceJudge
from agents.prompts import relevance_choice_user
from agents.threshold_files import thresholds_path
from commcp_runtime.config import load_config
from commcp_runtime.config.sections import AgentConfig, RelevancePrompt
from commcp_runtime.errors import ConfigError
from commcp_runtime.schema import ObjectInfo
from tests.fakes.models import RecordingClient

PAPER = (
    "Your observe a chair now. Your partner wants to find a towel. Since you are in different "
    "locations, you need to assess if it's worthwhile for your partner to come for a towel. You "
    "have four options: A, B, C, D. A: a chair and a towel are the same. B: they are highly "
    "relevant. C: not strongly related. D: a common feature. You should only output one letter."
)


def sentences(text: str) -> list[str]:
    return sorted(s for s in re.split(r"(?<=\.) ", text) if s)


def test_paper_order_is_the_default_and_unchanged() -> None:
    assert relevance_choice_user("a chair", "a towel", "") == PAPER
    assert relevance_choice_user("a chair", "a towel", "", "paper") == PAPER
    with_analysis = relevance_choice_user("a chair", "a towel", "it is a bathroom item")
    assert with_analysis.startswith("Your observe a chair now. Your partner")
    assert with_analysis.endswith(
        "A, B, C, D. Here is your previous analysis: it is a bathroom item. You should only output one letter."
    )


@pytest.mark.parametrize("analysis", ["", "towels hang in bathrooms"])
def test_request_first_is_the_same_sentences_with_the_object_last(analysis: str) -> None:
    paper = relevance_choice_user("a chair", "a towel", analysis, "paper")
    first = relevance_choice_user("a chair", "a towel", analysis, "request-first")
    assert first != paper and sentences(first) == sentences(paper)
    assert first.startswith("Your partner wants to find a towel.")
    assert first.index("a chair") > first.index("You have four options: A, B, C, D.")
    assert first.endswith(" You should only output one letter.")


def test_request_first_prompts_of_one_request_share_all_but_the_object_part() -> None:
    a = relevance_choice_user("a chair", "a towel", "", "request-first")
    b = relevance_choice_user("a kitchen counter", "a towel", "", "request-first")
    shared = len(a[: next(i for i, (x, y) in enumerate(zip(a, b, strict=False)) if x != y)])
    assert a[:shared].endswith("Your observe a ") and shared > 0.6 * len(a)
    paper = [relevance_choice_user(o, "a towel", "") for o in ("a chair", "a kitchen counter")]
    assert paper[0][:15] == paper[1][:15] and paper[0][15] != paper[1][15]  # "Your observe a "


def test_the_key_is_validated_and_has_its_own_thresholds() -> None:
    with pytest.raises(ConfigError, match=r"agent\.relevance_prompt"):
        AgentConfig(relevance_prompt="object-last")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="request-first"):
        relevance_choice_user("a chair", "a towel", "", "reversed")
    paper = load_config(None, ["models.llm.name=smollm2"])
    first = load_config(None, ["models.llm.name=smollm2", "agent.relevance_prompt=request-first"])
    assert first.agent.relevance_prompt == "request-first"
    assert thresholds_path(paper).name == "smollm2.json"
    assert thresholds_path(first).name == "smollm2-request-first.json"


@pytest.mark.parametrize("order", ["paper", "request-first"])
def test_the_agents_judge_asks_in_the_configured_order(order: RelevancePrompt) -> None:
    llm = RecordingClient()
    agent = AgentConfig(skip_analysis=True, relevance_prompt=order)
    judge = RelevanceJudge.for_agent(llm, 7, agent)  # type: ignore[arg-type]
    obj = ObjectInfo(
        instance_id=3, category="chair", colour="red", position=(1.0, 2.0, 0.0), room="kitchen", state="", pixels=100
    )
    request = PartnerRequest(owner="r1", qid="q1", question="Where is the towel?", targets=("towel",))
    asyncio.run(judge.judge(obj, request, 0.0))
    assert [messages[-1].content for messages in llm.asked] == [relevance_choice_user("a chair", "towel", "", order)]
