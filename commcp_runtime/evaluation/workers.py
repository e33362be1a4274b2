"""The inference worker replicas shared by every episode of a bench invocation."""

from __future__ import annotations

import asyncio
import time
from contextlib import ExitStack
from dataclasses import dataclass, field
from pathlib import Path

from commcp_runtime.config import ModelConfig, RunConfig
from commcp_runtime.errors import CommCPError
from commcp_runtime.evaluation.procs import ProcessGroup
from commcp_runtime.launcher import ProcSpec, free_port, module_argv

READY_TEXT = "serving "
READY_TIMEOUT_S = 300.0


def shared_models(configs: list[RunConfig]) -> list[ModelConfig]:
    """Every distinct (name, backend) model any episode's method needs."""
    from commcp_runtime.up import worker_models

    seen: dict[tuple[str, str], ModelConfig] = {}
    for cfg in configs:
        for model in worker_models(cfg):
            seen.setdefault((model.name, model.backend), model)
    return list(seen.values())


def worker_specs(models: list[ModelConfig], replicas: int, port: int, tag: str) -> list[ProcSpec]:
    """The first replica listens on ``port``; the others connect to it (one endpoint for agents)."""
    specs: list[ProcSpec] = []
    for model in models:
        for _i in range(replicas):
            bus = ["--listen", f"tcp/127.0.0.1:{port}"] if not specs else ["--connect", f"tcp/127.0.0.1:{port}"]
            argv = module_argv("commcp_runtime", "worker", "--model", model.name, "--backend", model.backend,
                               "--replica", f"{tag}-{len(specs)}", *bus,
                               *(["--path", model.path] if model.path else []))
            specs.append(ProcSpec(f"worker-{len(specs)}", argv))
    return specs


@dataclass
class SharedWorkers:
    """Start the workers, wait until each serves, stop them on exit."""

    models: list[ModelConfig]
    replicas: int
    log_path: Path
    endpoint: str = ""
    group: ProcessGroup | None = None
    _stack: ExitStack = field(default_factory=ExitStack)

    async def __aenter__(self) -> SharedWorkers:
        port = free_port()
        self.endpoint = f"tcp/127.0.0.1:{port}"
        self.log_path.parent.mkdir(parents=True, exist_ok=True)
        log = self._stack.enter_context(self.log_path.open("w", encoding="utf-8"))
        self.group = ProcessGroup(worker_specs(self.models, self.replicas, port, f"bench{port}"), log)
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
