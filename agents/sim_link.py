"""An agent's link to the sim host: its liveliness watch and its queries, asked again
while they get no reply, failing at once with :class:`SimGone` when the sim host is gone."""

from __future__ import annotations

import asyncio
import logging
from collections import deque
from collections.abc import AsyncIterator
from typing import Any

from commcp_runtime import keys
from commcp_runtime.bus import Bus
from commcp_runtime.config import RunConfig
from commcp_runtime.errors import BusError, BusTimeout, CommCPError, NoResponder
from commcp_runtime.schema import Action, Observation, ViewQuery

log = logging.getLogger("agent")
STEP_ATTEMPTS = 20
VIEWS_AHEAD = 8  # past views asked of the sim at once while rejoining
PROGRESS_EVERY = 100  # a progress line every this many re-lived views
RETRY_FIRST_S, RETRY_MAX_S = 0.5, 5.0  # pause before asking the sim again, doubling


class SimGone(CommCPError):
    """The sim host's liveliness token vanished: the episode cannot go on."""


class SimLink:
    """Robot ``rid``'s queries to the sim host of run ``cfg.run``, and the watch on its token."""

    def __init__(self, cfg: RunConfig, rid: str, bus: Bus) -> None:
        self.cfg, self.rid, self.bus = cfg, rid, bus
        self.gone = asyncio.Event()
        self._present = False
        self._watch: asyncio.Task[None] | None = None

    async def connect(self) -> None:
        """Wait (up to 120 s) for the sim host's token, then watch it."""
        run = self.cfg.run
        sim = self.bus.watch_members(keys.alive_sim(run))
        await sim.wait_until(bool, 120, what=f"the sim host of run {run} ({keys.alive_sim(run)})")
        self._present = True
        self._watch = asyncio.get_running_loop().create_task(self._watch_sim(sim))

    async def _watch_sim(self, watcher: Any) -> None:
        """Set ``gone`` when the sim host's liveliness token vanishes and does not come
        back within ``time.sim_grace_s`` (a router restart makes every token vanish and
        come back within a few seconds; a dead sim host's never does)."""
        grace = self.cfg.time.sim_grace_s
        while True:
            event = await watcher.events.get()
            if event.joined or watcher.members:
                continue
            log.warning(
                "%s: the sim host's liveliness token vanished; waiting up to %.0f s for it to come back",
                self.rid,
                grace,
            )
            try:
                await watcher.wait_until(bool, grace, what="the sim host's token")
            except BusError:
                self._present = False
                self.gone.set()
                return
            log.info("%s: the sim host is back on the bus", self.rid)

    def error(self) -> SimGone:
        run = self.cfg.run
        return SimGone(
            f"the sim host of run {run} is gone (its liveliness token {keys.alive_sim(run)} vanished): "
            f"robot {self.rid} stops, the episode cannot go on without it"
        )

    async def ask(self, key: str, payload: bytes, what: str) -> bytes:
        """A query to the sim host, asked again (pausing 0.5 s, doubling up to 5 s) while it
        gets no reply; fails at once when the sim host is gone."""
        loop, timeout, pause = asyncio.get_running_loop(), self.cfg.time.barrier_timeout_s, RETRY_FIRST_S
        for attempt in range(1, STEP_ATTEMPTS + 1):
            asked = loop.time()
            try:
                return await self.bus.query_one(key, payload, timeout=timeout)
            except (BusTimeout, NoResponder):
                pass  # no reply: ask again (a RemoteError, the sim's refusal, is raised)
            if self.gone.is_set() or not self._present:
                raise self.error()
            waited = loop.time() - asked
            why = (
                f"no reply within {waited:.0f} s"
                if waited >= timeout
                else f"no sim host answered {key} (none serves it now)"
            )
            log.info(
                "%s of %s: %s (attempt %d of %d); asking again in %.1f s",
                what,
                self.rid,
                why,
                attempt,
                STEP_ATTEMPTS,
                pause,
            )
            await asyncio.sleep(pause)
            pause = min(pause * 2, RETRY_MAX_S)
        raise CommCPError(f"the sim host did not answer {what} of {self.rid} in {STEP_ATTEMPTS} attempts")

    async def step(self, action: Action) -> Observation:
        key = keys.sim_step(self.cfg.run, self.rid)
        return Observation.from_bytes(await self.ask(key, action.to_bytes(), f"step {action.seq}"))

    async def past_views(self, count: int, ahead: int = VIEWS_AHEAD) -> AsyncIterator[Observation]:
        """This robot's first ``count`` views re-rendered by the sim, in order, with up to
        ``ahead`` of them asked for at once."""
        key = keys.sim_view(self.cfg.run, self.rid)

        def ask(i: int) -> asyncio.Task[bytes]:
            return asyncio.ensure_future(self.ask(key, ViewQuery(index=i).to_bytes(), f"view {i}"))

        pending = deque(ask(i) for i in range(min(ahead, count)))
        asked, started = len(pending), asyncio.get_running_loop().time()
        try:
            for i in range(count):
                payload = await pending.popleft()
                if asked < count:
                    pending.append(ask(asked))
                    asked += 1
                if (i + 1) % PROGRESS_EVERY == 0:
                    log.info(
                        "%s: %d of %d past views re-lived (%.1f s)",
                        self.rid,
                        i + 1,
                        count,
                        asyncio.get_running_loop().time() - started,
                    )
                yield Observation.from_bytes(payload)
        finally:
            for task in pending:
                task.cancel()
