"""Shared fakes for the tests: an in-memory bus (:class:`MemoryBus` on a
:class:`MemoryNetwork`, the interface of :class:`commcp_runtime.bus.Bus`) and message
factories (:mod:`tests.fakes.messages`)."""

from tests.fakes import messages
from tests.fakes.memory_bus import MemoryBus, MemoryNetwork

__all__ = ["MemoryBus", "MemoryNetwork", "messages"]
