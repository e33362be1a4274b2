"""The bus: one Zenoh session per process, with its publish / subscribe, query and
liveliness operations (each in its own module), opened and closed here."""

from __future__ import annotations

import asyncio

from commcp_runtime.bus.liveliness import Liveliness
from commcp_runtime.bus.opening import Opening, clear_stale_socket, open_error
from commcp_runtime.bus.pubsub import PubSub
from commcp_runtime.bus.queries import Queries
from commcp_runtime.config.bus import BusConfig
from commcp_runtime.errors import BusError


class Bus(PubSub, Queries, Liveliness):
    """One process' Zenoh session, driven from an asyncio loop."""

    @classmethod
    async def open(cls, config: BusConfig | None = None) -> Bus:
        """Open the session; BusError (one line, naming the endpoints) when it cannot listen,
        or cannot reach its connect endpoints within ``config.connect_timeout_s``."""
        config = config or BusConfig()
        if config.mode != "client":
            for endpoint in config.listen:
                clear_stale_socket(endpoint)
        opening = Opening(config.to_zenoh(), asyncio.get_running_loop())
        try:
            session = await opening.wait()
        except asyncio.CancelledError:
            # Stopped while the session was opening (a signal during start-up, perhaps while
            # it waits for its connect endpoints): leave the open to its daemon thread, which
            # closes the session if it still opens, so the process exits at once.
            opening.abandon()
            raise
        except Exception as exc:  # zenoh raises its own ZError on bad endpoints / ports
            raise BusError(open_error(config, exc)) from None
        return cls(session=session, loop=asyncio.get_running_loop())

    async def __aenter__(self) -> Bus:
        return self

    async def __aexit__(self, *_exc: object) -> None:
        await self.close()
