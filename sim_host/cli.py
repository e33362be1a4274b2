"""``commcp sim`` (also ``python -m sim_host``): the sim host process."""

from __future__ import annotations

from commcp_runtime.command import Command

# The sections the sim host reads (listed key by key in its --help).
SECTIONS = ("scene", "robots", "camera", "sim", "time", "agent", "models", "rerun", "output", "bus")
COMMAND = Command(
    "sim", "run the sim host: world, rendering, motion, clock, scoring", "sim_host.process:main", sections=SECTIONS
)
