"""The fast lane's guard (tests/conftest.py): a test outside the bus' own that opens a
Zenoh session fails, naming the way out."""

from __future__ import annotations

import asyncio

import pytest

from commcp_runtime.bus import Bus
from commcp_runtime.errors import BusError


def test_a_fast_test_that_opens_a_zenoh_session_is_refused() -> None:
    async def scenario() -> None:
        async with await Bus.open():
            pass

    with pytest.raises(BusError, match="opens a Zenoh session in the fast lane: use tests/fakes' MemoryBus"):
        asyncio.run(scenario())
