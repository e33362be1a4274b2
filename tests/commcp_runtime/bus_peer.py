"""A child process for the bus tests: echo queryable, ping -> pong relay, a liveliness token."""

from __future__ import annotations

import sys

from commcp_runtime.bus import Bus, BusConfig
from commcp_runtime.process import run_async


async def serve(endpoint: str) -> int:
    async with await Bus.open(BusConfig(listen=(endpoint,))) as bus:

        async def echo(_key: str, payload: bytes) -> bytes:
            return payload[::-1]

        bus.queryable("t/echo", echo)
        pings = bus.subscribe("t/ping")
        bus.declare_token("t/alive/server")
        print("READY", flush=True)
        async for sample in pings:
            bus.publish("t/pong", sample.payload)
    return 0


if __name__ == "__main__":
    sys.exit(run_async(lambda: serve(sys.argv[1])))
