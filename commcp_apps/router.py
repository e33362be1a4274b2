"""``commcp router``: a Zenoh session in router mode for multi-host deployments."""

from __future__ import annotations

import argparse
import asyncio
import logging

from commcp_runtime.bus import Bus, BusConfig
from commcp_runtime.process import run_async

log = logging.getLogger(__name__)


async def serve_router(listen: tuple[str, ...], connect: tuple[str, ...] = ()) -> int:
    """Route for clients and peers until stopped (SIGINT / SIGTERM)."""
    async with await Bus.open(BusConfig(mode="router", listen=listen, connect=connect)) as bus:
        log.info("router %s listening on %s", bus.zid(), ", ".join(listen))
        await asyncio.Event().wait()
    return 0


def main(args: argparse.Namespace, _overrides: list[str]) -> int:
    listen = tuple(args.listen or ["tcp/127.0.0.1:7447"])
    return run_async(lambda: serve_router(listen, tuple(args.connect or [])))
