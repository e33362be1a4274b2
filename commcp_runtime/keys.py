"""The key-expression scheme (**contract**; docs/architecture.md, Key expressions), in one place.

Everything of a run lives under ``commcp/<run>/``; liveliness tokens under
``commcp/<run>/@alive/...`` would be invalid (``@`` chunks are verbatim), so they live at
``commcp/<run>/alive/...`` — the documented equivalent of ``@alive/``.
Inference keys are shared across runs (``commcp/infer/<model>/...``) so that many runs can
use the same worker replicas.
"""

from __future__ import annotations

import re

from commcp_runtime.errors import CommCPError

ROOT = "commcp"
_CHUNK = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,127}$")


def check_chunk(value: str, what: str) -> str:
    """A run, robot or model id usable as one key chunk (no '/', '*', '$', '?', '#')."""
    if not _CHUNK.match(value):
        raise CommCPError(f"{what} {value!r} is not a valid key chunk: use letters, digits, '_', '-', '.'")
    return value


def model_chunk(model: str) -> str:
    """A model name (which may be a path or contain '/') as one key chunk."""
    cleaned = re.sub(r"[^A-Za-z0-9_.-]", "_", model).strip("_.-") or "model"
    return check_chunk(cleaned[:128], "model")


def run_prefix(run: str) -> str:
    return f"{ROOT}/{check_chunk(run, 'run id')}"


def sim_episode(run: str) -> str:
    return f"{run_prefix(run)}/sim/episode"


def sim_answer_key(run: str) -> str:
    """The scene knowledge the stand-in worker plays its model with (``AnswerKey``):
    served by the sim host, readable by the worker alone (never by a robot)."""
    return f"{run_prefix(run)}/sim/answer-key"


def sim_step(run: str, rid: str) -> str:
    return f"{run_prefix(run)}/sim/robot/{check_chunk(rid, 'robot id')}/step"


def sim_rejoin(run: str, rid: str) -> str:
    """What the sim knows of a robot's progress, for a restarted agent (``RejoinQuery`` in,
    ``Rejoin`` out)."""
    return f"{run_prefix(run)}/sim/robot/{check_chunk(rid, 'robot id')}/rejoin"


RECORD_ASKER = "sim"  # the asker a history serves everything to: the sim host's record


def sim_history(run: str, rid: str, asker: str) -> str:
    """The sim host's record of a robot's publications, served like the robot's own
    ``history`` (``HistoryQuery`` in, ``History`` out): for partners once the robot itself
    is gone. The key ends in the asking robot (the access control lets a robot ask only as
    itself); the reply holds only what was published for the asker."""
    return f"{run_prefix(run)}/sim/robot/{check_chunk(rid, 'robot id')}/history/{_asker(asker)}"


def sim_history_all(run: str, rid: str) -> str:
    """What the sim host serves ``rid``'s record on: every asker."""
    return f"{run_prefix(run)}/sim/robot/{check_chunk(rid, 'robot id')}/history/*"


def history_asker(key: str) -> str:
    """The asking robot (or :data:`RECORD_ASKER`) a history query's key ends in."""
    asker = key.rsplit("/", 1)[-1]
    return _asker(asker)


def _asker(asker: str) -> str:
    return asker if asker == RECORD_ASKER else check_chunk(asker, "asking robot id")


def sim_view(run: str, rid: str) -> str:
    """A robot's past observation ``i`` re-rendered (``ViewQuery`` in, ``Observation`` out), to rebuild its maps."""
    return f"{run_prefix(run)}/sim/robot/{check_chunk(rid, 'robot id')}/view"


def robot_topic(run: str, rid: str, topic: str, to: str | None = None) -> str:
    """Robot ``rid``'s key for ``topic``. A message or a shared answer is addressed: its key
    ends in the receiver (``to``), so Zenoh routes it to that robot only (and to the
    wildcard subscribers: the sim host's record, viewers); requests and status are for all."""
    if topic not in ROBOT_TOPICS:
        raise CommCPError(f"unknown robot topic {topic!r}; one of {', '.join(ROBOT_TOPICS)}")
    key = f"{run_prefix(run)}/robot/{check_chunk(rid, 'robot id')}/{topic}"
    if (topic in DIRECT_TOPICS) != (to is not None):
        need = "needs its receiver" if topic in DIRECT_TOPICS else "is for every robot and takes no receiver"
        raise CommCPError(f"robot topic {topic!r} {need}")
    return key if to is None else f"{key}/{check_chunk(to, 'receiver id')}"


def robot_topic_all(run: str, topic: str) -> str:
    """Every robot's ``topic`` in a run (for subscribers); for a message or an answer, whatever its receiver."""
    if topic not in ROBOT_TOPICS:
        raise CommCPError(f"unknown robot topic {topic!r}; one of {', '.join(ROBOT_TOPICS)}")
    return f"{run_prefix(run)}/robot/*/{topic}" + ("/*" if topic in DIRECT_TOPICS else "")


def robot_everything(run: str) -> str:
    """Every robot publication of a run, addressed or not (the sim host's record, viewers)."""
    return f"{run_prefix(run)}/robot/**"


def robot_inbox(run: str, rid: str) -> list[str]:
    """What robot ``rid`` subscribes to: every robot's requests and status, and the messages
    and answers addressed to ``rid`` (``robot/*/message/<rid>``): never another's."""
    check_chunk(rid, "robot id")
    broadcast = [robot_topic_all(run, t) for t in ROBOT_TOPICS if t not in DIRECT_TOPICS]
    return [*broadcast, *(f"{run_prefix(run)}/robot/*/{t}/{rid}" for t in DIRECT_TOPICS)]


def receiver_of_key(key: str) -> str | None:
    """The receiver of an addressed ``.../robot/<rid>/<topic>/<receiver>`` key; None for a key
    published for every robot."""
    parts = key.split("/")
    try:
        i = parts.index("robot")
    except ValueError:
        return None
    return parts[i + 3] if len(parts) == i + 4 and parts[i + 2] in DIRECT_TOPICS else None


def robot_of_key(key: str) -> str:
    """The robot id in a ``.../robot/<rid>/...`` key."""
    parts = key.split("/")
    try:
        return parts[parts.index("robot") + 1]
    except (ValueError, IndexError):
        raise CommCPError(f"key {key!r} names no robot") from None


def robot_history(run: str, rid: str, asker: str) -> str:
    """A robot's queryable that re-serves its past publications (recovery of lost samples),
    asked as ``asker`` (``HistoryQuery`` in, ``History`` out): the reply holds what was
    published for ``asker`` (everything for :data:`RECORD_ASKER`) and names the seqs it
    leaves out."""
    return f"{run_prefix(run)}/robot/{check_chunk(rid, 'robot id')}/history/{_asker(asker)}"


def robot_history_all(run: str, rid: str) -> str:
    """What a robot serves its history on: every asker."""
    return f"{run_prefix(run)}/robot/{check_chunk(rid, 'robot id')}/history/*"


def results(run: str) -> str:
    return f"{run_prefix(run)}/results"


INFER_KINDS = ("choice", "choice-batch", "generate", "generate-batch")


def infer(model: str, kind: str) -> str:
    if kind not in INFER_KINDS:
        raise CommCPError(f"unknown inference kind {kind!r}")
    return f"{ROOT}/infer/{model_chunk(model)}/{kind}"


def infer_replica(model: str, kind: str, replica: str) -> str:
    """A replica's own queryable key, so fan-out queries see every replica."""
    return f"{infer(model, kind)}/{check_chunk(replica, 'replica id')}"


def alive_sim(run: str) -> str:
    return f"{run_prefix(run)}/alive/sim"


def alive_robot(run: str, rid: str) -> str:
    return f"{run_prefix(run)}/alive/robot/{check_chunk(rid, 'robot id')}"


def alive_robots(run: str) -> str:
    return f"{run_prefix(run)}/alive/robot/*"


def alive_infer(model: str, replica: str) -> str:
    return f"{ROOT}/alive/infer/{model_chunk(model)}/{check_chunk(replica, 'replica id')}"


def alive_infer_all(model: str) -> str:
    return f"{ROOT}/alive/infer/{model_chunk(model)}/*"


def last_chunk(key: str) -> str:
    return key.rsplit("/", 1)[-1]


ROBOT_TOPICS = ("request", "message", "answer", "status")
DIRECT_TOPICS = ("message", "answer")  # addressed to one robot: the key ends in the receiver
