"""The agents' client for inference workers: ``await llm.choice(...)``, ``await llm.generate(...)``.

Replicas of a model announce themselves with liveliness tokens
(``commcp/alive/infer/<model>/<replica>``) and serve ``commcp/infer/<model>/<kind>/<replica>``.
The client sends each query to the live replica with the fewest queries in flight, and
retries on another replica after a timeout, an overload reply or a vanished replica; when
none is left it fails with a clear :class:`~commcp_runtime.errors.CommCPError`.
"""

from __future__ import annotations

import itertools
import logging
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol, TypeVar

import numpy as np

from commcp_runtime import keys
from commcp_runtime.bus import Bus, MembershipWatcher
from commcp_runtime.errors import BusError, CommCPError
from commcp_runtime.schema import ChatMessage, ChoiceQuery, ChoiceReply, GenerateQuery, GenerateReply

log = logging.getLogger(__name__)


class _Reply(Protocol):
    @property
    def error(self) -> str: ...


R = TypeVar("R", bound=_Reply)
OVERLOAD_MARK = "overload"


@dataclass(frozen=True)
class ChoiceResult:
    probabilities: dict[str, float]
    model: str
    backend: str
    oracle: bool
    compute_s: float
    queue_s: float = 0.0
    batch_size: int = 1


@dataclass(frozen=True)
class GenerateResult:
    text: str
    model: str
    backend: str
    oracle: bool
    compute_s: float


def chat(system: str | None, user: str) -> tuple[ChatMessage, ...]:
    """Chat messages for a system + user prompt."""
    turns = [ChatMessage(role="system", content=system)] if system else []
    return (*turns, ChatMessage(role="user", content=user))


class InferenceClient:
    """Queries one model's worker replicas over the bus."""

    def __init__(self, bus: Bus, model: str, run: str, sender: str, timeout: float = 120.0,
                 attempts: int = 3) -> None:
        self.bus, self.model, self.run, self.sender = bus, model, run, sender
        self.timeout, self.attempts = timeout, attempts
        self._seq = itertools.count()
        self._in_flight: dict[str, int] = {}
        self._watcher: MembershipWatcher = bus.watch_members(keys.alive_infer_all(model))

    async def wait_ready(self, timeout: float = 60.0) -> None:
        try:
            await self._watcher.wait_until(bool, timeout, what=f"an inference worker for {self.model!r}")
        except BusError:
            raise CommCPError(
                f"no inference worker serves model {self.model!r} after {timeout:.0f} s; start one with "
                f"`commcp worker --model {self.model} ...` (same --connect endpoint)"
            ) from None

    def replicas(self) -> list[str]:
        return sorted(keys.last_chunk(k) for k in self._watcher.members)

    async def choice(self, messages: tuple[ChatMessage, ...], options: tuple[str, ...],
                     context: dict[str, Any] | None = None, image: np.ndarray | None = None,
                     seed: int = 0, sim_time: float = 0.0) -> ChoiceResult:
        query = ChoiceQuery(run=self.run, sender=self.sender, seq=next(self._seq), sim_time=sim_time,
                            model=self.model, messages=messages, options=options, image=image,
                            context=context or {}, seed=seed)
        reply = await self._ask("choice", query.to_bytes(), ChoiceReply.from_bytes)
        return ChoiceResult(dict(zip(reply.options, reply.probabilities, strict=True)), reply.model,
                            reply.backend, reply.oracle, reply.compute_s, reply.queue_s, reply.batch_size)

    async def generate(self, messages: tuple[ChatMessage, ...], max_new_tokens: int = 128,
                       temperature: float = 0.0, context: dict[str, Any] | None = None,
                       seed: int = 0, sim_time: float = 0.0) -> GenerateResult:
        query = GenerateQuery(run=self.run, sender=self.sender, seq=next(self._seq), sim_time=sim_time,
                              model=self.model, messages=messages, max_new_tokens=max_new_tokens,
                              temperature=temperature, context=context or {}, seed=seed)
        reply = await self._ask("generate", query.to_bytes(), GenerateReply.from_bytes)
        return GenerateResult(reply.text, reply.model, reply.backend, reply.oracle, reply.compute_s)

    async def _ask(self, kind: str, payload: bytes, decode: Callable[[bytes], R]) -> R:
        tried: list[str] = []
        last_error = ""
        for _ in range(self.attempts):
            replica = self._pick(exclude=tried)
            if replica is None:
                break
            tried.append(replica)
            reply, error = await self._ask_replica(kind, replica, payload, decode)
            if reply is not None:
                return reply
            last_error = error
            log.warning("replica %s of %s: %s; retrying elsewhere", replica, self.model, error)
        if not tried:
            raise CommCPError(f"no live inference replica for model {self.model!r}")
        raise CommCPError(f"{kind} on {self.model!r} failed on replicas {', '.join(tried)}: {last_error}")

    async def _ask_replica(
        self, kind: str, replica: str, payload: bytes, decode: Callable[[bytes], R]
    ) -> tuple[R | None, str]:
        """(reply, "") on success; (None, reason) when another replica should be tried."""
        key = keys.infer_replica(self.model, kind, replica)
        self._in_flight[replica] = self._in_flight.get(replica, 0) + 1
        try:
            replies = await self.bus.query(key, payload, timeout=self.timeout)
        finally:
            self._in_flight[replica] -= 1
        if not replies:
            return None, f"no reply within {self.timeout:.0f} s"
        if not replies[0].ok:
            error = replies[0].error
        else:
            reply = decode(replies[0].payload)
            error = reply.error
            if not error:
                return reply, ""
        if OVERLOAD_MARK in error.lower() or error.strip().lower() == "timeout":
            return None, error  # Zenoh's own query timeout arrives as an error reply "Timeout"
        raise CommCPError(f"{kind} on {self.model!r} (replica {replica}): {error}")

    def _pick(self, exclude: list[str]) -> str | None:
        live = [r for r in self.replicas() if r not in exclude]
        if not live:
            return None
        return min(live, key=lambda r: (self._in_flight.get(r, 0), r))

