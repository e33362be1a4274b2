from __future__ import annotations

import pytest

from commcp_runtime import keys
from commcp_runtime.errors import CommCPError


def test_scheme() -> None:
    assert keys.sim_episode("run1") == "commcp/run1/sim/episode"
    assert keys.sim_step("run1", "r0") == "commcp/run1/sim/robot/r0/step"
    assert keys.robot_topic("run1", "r1", "message", "r2") == "commcp/run1/robot/r1/message/r2"
    assert keys.robot_topic("run1", "r1", "status") == "commcp/run1/robot/r1/status"
    assert keys.robot_topic_all("run1", "answer") == "commcp/run1/robot/*/answer/*"
    assert keys.robot_topic_all("run1", "request") == "commcp/run1/robot/*/request"
    assert keys.results("run1") == "commcp/run1/results"
    assert keys.infer("SmolLM2-135M", "choice") == "commcp/infer/SmolLM2-135M/choice"
    assert keys.infer_replica("m", "choice", "w0") == "commcp/infer/m/choice/w0"
    assert keys.alive_robot("run1", "r0") == "commcp/run1/alive/robot/r0"
    assert keys.robot_of_key("commcp/run1/robot/r7/status") == "r7"
    assert keys.robot_of_key("commcp/run1/robot/r7/answer/r2") == "r7"
    assert keys.receiver_of_key("commcp/run1/robot/r7/answer/r2") == "r2"
    assert keys.receiver_of_key("commcp/run1/robot/r7/request") is None


def test_messages_and_answers_are_addressed() -> None:
    with pytest.raises(CommCPError, match="needs its receiver"):
        keys.robot_topic("run1", "r1", "message")
    with pytest.raises(CommCPError, match="takes no receiver"):
        keys.robot_topic("run1", "r1", "request", "r2")
    with pytest.raises(CommCPError):
        keys.robot_topic("run1", "r1", "answer", "r*")


def test_a_robot_subscribes_to_what_is_addressed_to_it_only() -> None:
    """Zenoh's own matching: r1's subscriptions take partners' broadcasts and what is sent to
    r1, never a message or answer to r2; the record's wildcard takes everything."""
    zenoh = pytest.importorskip("zenoh")
    inbox = [zenoh.KeyExpr(k) for k in keys.robot_inbox("run1", "r1")]
    everything = zenoh.KeyExpr(keys.robot_everything("run1"))

    def hears(subs: list[object], key: str) -> bool:
        return any(s.intersects(zenoh.KeyExpr(key)) for s in subs)  # type: ignore[attr-defined]

    for key in (
        keys.robot_topic("run1", "r0", "message", "r1"),
        keys.robot_topic("run1", "r0", "answer", "r1"),
        keys.robot_topic("run1", "r0", "request"),
        keys.robot_topic("run1", "r2", "status"),
    ):
        assert hears(inbox, key) and hears([everything], key), key
    for key in (keys.robot_topic("run1", "r0", "message", "r2"), keys.robot_topic("run1", "r0", "answer", "r2")):
        assert not hears(inbox, key) and hears([everything], key), key
    assert not hears([everything], keys.robot_topic("run2", "r0", "message", "r1"))


def test_runs_do_not_overlap() -> None:
    assert not keys.robot_topic_all("a", "message").startswith(keys.run_prefix("ab") + "/")


@pytest.mark.parametrize("bad", ["", "a/b", "a*", "$x", "a?b", "a#"])
def test_bad_chunks_are_rejected(bad: str) -> None:
    with pytest.raises(CommCPError):
        keys.sim_step("run", bad)


def test_model_paths_become_one_chunk() -> None:
    assert keys.model_chunk("HuggingFaceTB/SmolLM2-135M") == "HuggingFaceTB_SmolLM2-135M"
