"""The router's access-control rules, derived from the key scheme (:mod:`commcp_runtime.keys`).

Subjects are the common names of the process certificates (``commcp deploy certs``):

* robot ``rK`` publishes only under ``robot/rK/...`` (its messages and answers under
  ``robot/rK/{message,answer}/<receiver>``), declares only its own ``history``
  queryable and ``alive/robot/rK`` token, queries only its own sim keys (step, rejoin,
  view), the episode, partners' histories (its own and the sim's record of them), asked
  as itself (``.../history/rK``: the reply holds only what was published for it), and the
  inference keys; it receives partners' requests and status, the messages and answers
  addressed to it (``robot/*/{message,answer}/rK``: never another's) and liveliness;
  never ``sim/answer-key`` nor the ``results`` (both hold the ground truth: the scene's
  objects, the correct letters);
* ``sim`` alone serves ``sim/**`` and publishes ``results``;
* ``worker`` alone serves ``infer/**``, and alone may ask ``sim/answer-key`` (the scene
  knowledge its stand-in model plays with; a robot's ``sim/...`` queries name only the
  episode and its own keys, so no robot can read it).

Everything else is denied (``default_permission: "deny"``). ``run`` is one run id or ``*``
(every run).
"""

from __future__ import annotations

from typing import Any

from commcp_runtime.errors import CommCPError
from commcp_runtime.keys import DIRECT_TOPICS, RECORD_ASKER, ROBOT_TOPICS, ROOT, check_chunk

ANSWER_KEY = "sim/answer-key"  # keys.sim_answer_key without its run prefix

ALIVE = ("liveliness_token", "declare_liveliness_subscriber", "liveliness_query")
SERVICES = ("router", "sim", "worker")  # the services' certificate names: never a robot's


def _rule(rid: str, messages: list[str], flows: list[str], key_exprs: list[str]) -> dict[str, Any]:
    return {"id": rid, "messages": messages, "flows": flows, "permission": "allow", "key_exprs": key_exprs}


def _watch_alive(name: str, run: str) -> list[dict[str, Any]]:
    """Seeing liveliness tokens (membership) of the run and of the workers."""
    alive = [f"{ROOT}/{run}/alive/**", f"{ROOT}/alive/**"]
    return [
        _rule(f"{name}-watch-alive", list(ALIVE[1:]), ["ingress"], alive),
        _rule(f"{name}-see-alive", ["liveliness_token", "reply"], ["egress"], alive),
    ]


def robot_rules(rid: str, run: str) -> list[dict[str, Any]]:
    p = f"{ROOT}/{run}"
    own = [f"{p}/robot/{rid}/{t}" + ("/*" if t in DIRECT_TOPICS else "") for t in ROBOT_TOPICS]
    asks = [
        f"{p}/sim/episode",
        *(f"{p}/sim/robot/{rid}/{k}" for k in ("step", "rejoin", "view")),
        f"{p}/sim/robot/*/history/{rid}",
        f"{p}/robot/*/history/{rid}",
        f"{ROOT}/infer/**",
    ]
    hears = [f"{p}/robot/*/{t}" + (f"/{rid}" if t in DIRECT_TOPICS else "") for t in ROBOT_TOPICS]
    history = [f"{p}/robot/{rid}/history/*"]
    return [
        _rule(f"{rid}-publish", ["put"], ["ingress"], own),
        _rule(f"{rid}-subscribe", ["declare_subscriber"], ["ingress"], hears),
        _rule(f"{rid}-hear", ["put"], ["egress"], hears),
        _rule(f"{rid}-ask", ["query"], ["ingress"], asks),
        _rule(f"{rid}-answers", ["reply"], ["egress"], asks),
        _rule(f"{rid}-serve-history", ["declare_queryable", "reply"], ["ingress"], history),
        _rule(f"{rid}-history-asked", ["query"], ["egress"], history),
        _rule(f"{rid}-token", ["liveliness_token"], ["ingress"], [f"{p}/alive/robot/{rid}"]),
        *_watch_alive(rid, run),
    ]


def sim_rules(run: str) -> list[dict[str, Any]]:
    p = f"{ROOT}/{run}"
    served = [f"{p}/sim/**"]
    return [
        _rule("sim-serve", ["declare_queryable", "reply"], ["ingress"], served),
        _rule("sim-asked", ["query"], ["egress"], served),
        _rule("sim-subscribe", ["declare_subscriber"], ["ingress"], [f"{p}/robot/**"]),
        _rule("sim-hear", ["put"], ["egress"], [f"{p}/robot/**"]),
        _rule("sim-results", ["put"], ["ingress"], [f"{p}/results"]),
        _rule("sim-ask-history", ["query"], ["ingress"], [f"{p}/robot/*/history/{RECORD_ASKER}"]),
        _rule("sim-history-answers", ["reply"], ["egress"], [f"{p}/robot/*/history/{RECORD_ASKER}"]),
        _rule("sim-token", ["liveliness_token"], ["ingress"], [f"{p}/alive/sim"]),
        *_watch_alive("sim", run),
    ]


def worker_rules(run: str = "*") -> list[dict[str, Any]]:
    served = [f"{ROOT}/infer/**"]
    key = [f"{ROOT}/{run}/{ANSWER_KEY}"]
    return [
        _rule("worker-serve", ["declare_queryable", "reply"], ["ingress"], served),
        _rule("worker-asked", ["query"], ["egress"], served),
        _rule("worker-ask-key", ["query"], ["ingress"], key),
        _rule("worker-key-answers", ["reply"], ["egress"], key),
        _rule("worker-token", ["liveliness_token"], ["ingress"], [f"{ROOT}/alive/infer/**"]),
        *_watch_alive("worker", "*"),
    ]


def access_control(robots: list[str], run: str = "*") -> dict[str, Any]:
    """Zenoh's ``access_control`` section for these robots (subjects by certificate CN)."""
    if run != "*":
        check_chunk(run, "run id")
    for rid in robots:
        check_chunk(rid, "robot id")
        if rid in SERVICES:
            raise CommCPError(f"robot id {rid!r} is the name of a service's certificate; use another")
    groups: dict[str, list[dict[str, Any]]] = {"sim": sim_rules(run), "worker": worker_rules(run)}
    groups.update({rid: robot_rules(rid, run) for rid in robots})
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": [rule for rules in groups.values() for rule in rules],
        "subjects": [{"id": name, "cert_common_names": [name]} for name in groups],
        "policies": [{"rules": [r["id"] for r in rules], "subjects": [name]} for name, rules in groups.items()],
    }
