"""Shared fakes for the tests: an in-memory bus (:class:`MemoryBus` on a
:class:`MemoryNetwork`, the interface of :class:`commcp_runtime.bus.Bus`), message
factories (:mod:`tests.fakes.messages`) and stand-ins for the inference client
(:mod:`tests.fakes.models`)."""

from tests.fakes import messages, models
from tests.fakes.memory_bus import MemoryBus, MemoryNetwork

__all__ = ["MemoryBus", "MemoryNetwork", "messages", "models"]
