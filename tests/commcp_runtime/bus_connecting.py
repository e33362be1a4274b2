"""A child process for the bus tests: prints CONNECTING, then opens a session that connects
to ``argv[1]`` (10 s connect timeout) under ``run_async``, as every ``commcp`` process does."""

from __future__ import annotations

import asyncio
import sys

from commcp_runtime.bus import Bus, BusConfig
from commcp_runtime.process import run_async


async def connect(endpoint: str) -> int:
    await asyncio.sleep(0)  # run_async's signal handlers are installed by now
    print("CONNECTING", flush=True)
    async with await Bus.open(BusConfig(connect=(endpoint,), connect_timeout_s=10.0)):
        return 0


if __name__ == "__main__":
    sys.exit(run_async(lambda: connect(sys.argv[1])))
