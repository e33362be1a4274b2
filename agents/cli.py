"""``commcp agent`` (also ``python -m agents``): one robot's agent process and its flags."""

from __future__ import annotations

import argparse

from commcp_runtime.command import Command


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--robot", required=True, metavar="RID", help="robot id, e.g. r0")


# The sections an agent reads (listed key by key in its --help).
SECTIONS = ("agent", "time", "models", "conformal", "rerun", "bus")
COMMAND = Command("agent", "run one robot's agent process", "agents.process:main", add_arguments, sections=SECTIONS)
