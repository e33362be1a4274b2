"""``commcp sim`` (also ``python -m sim_host``): the sim host process."""

from __future__ import annotations

from commcp_runtime.command import Command

COMMAND = Command("sim", "run the sim host: world, rendering, motion, clock, scoring", "sim_host.process:main")
