from __future__ import annotations

import pytest

from commcp_runtime import keys
from commcp_runtime.errors import CommCPError


def test_scheme() -> None:
    assert keys.sim_episode("run1") == "commcp/run1/sim/episode"
    assert keys.sim_step("run1", "r0") == "commcp/run1/sim/robot/r0/step"
    assert keys.robot_topic("run1", "r1", "message") == "commcp/run1/robot/r1/message"
    assert keys.robot_topic_all("run1", "answer") == "commcp/run1/robot/*/answer"
    assert keys.results("run1") == "commcp/run1/results"
    assert keys.infer("SmolLM2-135M", "choice") == "commcp/infer/SmolLM2-135M/choice"
    assert keys.infer_replica("m", "choice", "w0") == "commcp/infer/m/choice/w0"
    assert keys.alive_robot("run1", "r0") == "commcp/run1/alive/robot/r0"
    assert keys.robot_of_key("commcp/run1/robot/r7/status") == "r7"


def test_runs_do_not_overlap() -> None:
    assert not keys.robot_topic_all("a", "message").startswith(keys.run_prefix("ab") + "/")


@pytest.mark.parametrize("bad", ["", "a/b", "a*", "$x", "a?b", "a#"])
def test_bad_chunks_are_rejected(bad: str) -> None:
    with pytest.raises(CommCPError):
        keys.sim_step("run", bad)


def test_model_paths_become_one_chunk() -> None:
    assert keys.model_chunk("HuggingFaceTB/SmolLM2-135M") == "HuggingFaceTB_SmolLM2-135M"
