"""The runs' answer keys, for a stand-in model that plays a VLM with the scene's truth.

A stand-in backend (``answer_key_kinds``: the query kinds it needs the key for) may
know what the sim host knows of a run's scene: its rooms and the objects in each
(:class:`~commcp_runtime.schema.AnswerKey`). The agents never carry it (their queries
hold only what they perceived); the worker asks the sim host's
``commcp/<run>/sim/answer-key`` once per run (the access control lets only the worker
ask it) and adds the key to the context of each query of those kinds as ``answer_key``:
``{"scene_id": str, "rooms": {room: [instance ids]}}``. The key is a function of the
scene alone; a query names its episode's scene (``scene_id``, from the episode spec), so a
run id reused for another scene (``commcp up`` twice against one long-lived worker) gets
its own key, not the stale one.
"""

from __future__ import annotations

import asyncio
from collections import OrderedDict
from typing import Any, Protocol

from commcp_runtime import keys
from commcp_runtime.errors import BusError, CommCPError, SchemaError
from commcp_runtime.schema import AnswerKey

MAX_RUNS = 64  # the runs whose keys are kept (a worker serves many runs in turn)


class Querier(Protocol):
    async def query_one(self, key: str, payload: bytes = b"", timeout: float = 10.0) -> bytes: ...


def key_context(key: AnswerKey) -> dict[str, Any]:
    """An answer key as a query context's ``answer_key`` entry."""
    return {"scene_id": key.scene_id, "rooms": {r.room: list(r.objects) for r in key.rooms}}


class AnswerKeys:
    """Each run's answer key, asked of its sim host once (concurrent askers share one query)."""

    def __init__(self, bus: Querier, timeout_s: float = 5.0, max_runs: int = MAX_RUNS) -> None:
        self.bus, self.timeout_s, self.max_runs = bus, timeout_s, max_runs
        self._keys: OrderedDict[str, asyncio.Task[dict[str, Any]]] = OrderedDict()

    async def context(self, run: str, scene_id: str = "") -> dict[str, Any]:
        """The ``answer_key`` context entry of ``run`` (of its scene ``scene_id`` when given);
        CommCPError when its sim does not answer, or serves another scene."""
        task = self._keys.get(run)
        if task is None or _of_another_scene(task, scene_id):  # a run id reused for another episode
            task = asyncio.get_running_loop().create_task(self._fetch(run))
            self._keys[run] = task
            while len(self._keys) > self.max_runs:
                self._keys.popitem(last=False)
        self._keys.move_to_end(run)
        try:
            key = await asyncio.shield(task)
        except CommCPError:
            if self._keys.get(run) is task:
                del self._keys[run]  # asked again next time: the sim may not be up yet
            raise
        if scene_id and key["scene_id"] != scene_id:
            raise CommCPError(f"the answer key of run {run!r} is of scene {key['scene_id']!r}, not {scene_id!r}")
        return key

    async def _fetch(self, run: str) -> dict[str, Any]:
        try:
            payload = await self.bus.query_one(keys.sim_answer_key(run), timeout=self.timeout_s)
            key = AnswerKey.from_bytes(payload)
        except (BusError, SchemaError) as exc:
            raise CommCPError(f"no answer key for run {run!r}: {exc}") from None
        if key.run != run:
            raise CommCPError(f"the answer key for run {run!r} names run {key.run!r}")
        return key_context(key)


def _of_another_scene(task: asyncio.Task[dict[str, Any]], scene_id: str) -> bool:
    """Whether a fetched key is of another scene than ``scene_id`` ("": any scene will do)."""
    if not scene_id or not task.done() or task.exception() is not None:
        return False
    return bool(task.result()["scene_id"] != scene_id)
