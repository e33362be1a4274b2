"""The inference worker replicas shared by every episode of a bench invocation."""

from __future__ import annotations

import asyncio
import os
import time
from contextlib import ExitStack
from dataclasses import dataclass, field
from pathlib import Path

from commcp_apps.launcher import ProcSpec, RestartPolicy, ServedModel, Supervisor, local_hub, worker_argv
from commcp_runtime.config import RunConfig
from commcp_runtime.errors import CommCPError
from commcp_runtime.files import close_log, disk_errors, log_error

READY_TEXT = "serving "
READY_TIMEOUT_S = 300.0


def shared_models(configs: list[RunConfig]) -> list[ServedModel]:
    """Every distinct (name, backend) model any episode's method needs (served with the
    configuration of the first episode that needs it)."""
    from commcp_apps.up import worker_models

    seen: dict[tuple[str, str], ServedModel] = {}
    for cfg in configs:
        for served in worker_models(cfg):
            seen.setdefault((served.model.name, served.model.backend), served)
    return list(seen.values())


def worker_specs(
    models: list[ServedModel], replicas: int, sockets: Path, tag: str, policy: RestartPolicy
) -> tuple[list[ProcSpec], tuple[str, ...]]:
    """Every replica listens on its own Unix socket in ``sockets`` and connects to the
    earlier ones; agents connect to all of them, so losing any one replica (or restarting
    it) never cuts an agent off from the others. Returns the specs and the endpoints."""
    specs: list[ProcSpec] = []
    endpoints: list[str] = []
    for model in models:
        for _i in range(replicas):
            endpoint = local_hub(sockets, f"w{len(specs)}")
            # Replicas start together and one may load its model before it listens: each waits
            # for the earlier ones without limit (the bench's own ready check times out).
            bus = [
                "--listen",
                endpoint,
                *(arg for e in endpoints for arg in ("--connect", e)),
                "--bus.connect_timeout_s=0",
            ]
            argv = worker_argv(model, f"{tag}-{len(specs)}", *bus)
            specs.append(ProcSpec(f"worker-{len(specs)}", argv, restart=policy))
            endpoints.append(endpoint)
    return specs, tuple(endpoints)


@dataclass
class SharedWorkers:
    """Start the workers, wait until each serves, stop them on exit."""

    models: list[ServedModel]
    replicas: int
    log_path: Path
    sockets: Path
    policy: RestartPolicy = field(default_factory=RestartPolicy)
    endpoints: tuple[str, ...] = ()
    group: Supervisor | None = None
    _stack: ExitStack = field(default_factory=ExitStack)

    async def __aenter__(self) -> SharedWorkers:
        specs, self.endpoints = worker_specs(
            self.models, self.replicas, self.sockets, f"bench{os.getpid()}", self.policy
        )
        with disk_errors(self.log_path):
            self.log_path.parent.mkdir(parents=True, exist_ok=True)
            self._log = log = self.log_path.open("w", encoding="utf-8")
        self._stack.callback(close_log, log)
        self.group = Supervisor.logging_to(specs, log)
        try:
            await self.group.start()
            await self._ready(len(self.group.specs))
        except BaseException:
            await self.__aexit__()
            raise
        return self

    async def _ready(self, count: int) -> None:
        deadline = time.monotonic() + READY_TIMEOUT_S
        while self.log_path.read_text(encoding="utf-8", errors="replace").count(READY_TEXT) < count:
            if (disk := log_error(self._log)) is not None:
                raise disk  # the ready lines cannot reach the log: a full disk
            if self.failed():
                raise CommCPError(f"inference worker failed at start: {self.failed()} (see {self.log_path})")
            if time.monotonic() > deadline:
                raise CommCPError(f"inference workers not ready after {READY_TIMEOUT_S:.0f} s (see {self.log_path})")
            await asyncio.sleep(0.2)

    def failed(self) -> str:
        return self.group.failed_early() if self.group else ""

    async def __aexit__(self, *exc: object) -> None:
        if self.group is not None:
            await self.group.stop()
        self._stack.close()


@dataclass
class ExternalWorkers:
    """Workers someone else runs (``eval run --worker-connect ENDPOINT``: e.g. a GPU host's replicas
    reached through a Zenoh router), shared by the shards of a bench on many machines. The
    episodes' agents connect to ``endpoints`` and wait for a live replica as usual
    (``models.*.replica_wait_s``); nothing is started or stopped here."""

    endpoints: tuple[str, ...]
    group: Supervisor | None = None

    async def __aenter__(self) -> ExternalWorkers:
        return self

    async def __aexit__(self, *exc: object) -> None:
        return None

    def failed(self) -> str:
        return ""
