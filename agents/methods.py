"""The methods of the paper's evaluation as switches of one agent loop (docs/architecture.md, "Baselines")."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from agents.mapping.selection import FrontierRule
from commcp_runtime.errors import CommCPError

MessageFilter = Literal["conformal", "none", "random"]  # Method.message_filter


@dataclass(frozen=True)
class Method:
    """Which parts of the loop run.

    ``semantic_values``: EUC's VLM-driven value map guides frontier choice (else plain FBE).
    ``communicate``: send relevance messages to partners' requests and use received ones.
    ``message_filter``: ``conformal`` (calibrated thresholds), ``none`` (the LLM's letter
    sampled at its temperature, Ours-No-CP) or ``random`` (random observed objects, as many
    labelled A and as many labelled B as the conformal filter kept: Ours-Com-Control).
    ``answer_sharing``: answer partners' questions when confident, accept partners' answers.
    ``frontier_rule``: ``sample`` (EUC's weighted sampling) or ``best`` (FBE's fixed rule:
    the best-scored frontier, no random draws; the paper's MMFBE is deterministic).
    """

    name: str
    semantic_values: bool
    communicate: bool
    message_filter: MessageFilter
    answer_sharing: bool
    frontier_rule: FrontierRule = "sample"

    @property
    def needs_thresholds(self) -> bool:
        return self.communicate and self.message_filter in ("conformal", "random")


METHODS: dict[str, Method] = {
    m.name: m
    for m in (
        Method("commcp", True, True, "conformal", True),
        Method("no-cp", True, True, "none", True),
        Method("com-control", True, True, "random", True),
        Method("no-answer-sharing", True, True, "conformal", False),
        Method("mmeuc", True, False, "none", False),
        Method("mmfbe", False, False, "none", False, frontier_rule="best"),
    )
}


def method(name: str) -> Method:
    try:
        return METHODS[name]
    except KeyError:
        raise CommCPError(f"unknown method {name!r}; one of {', '.join(METHODS)}") from None
