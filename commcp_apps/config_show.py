"""``commcp config show [--config FILE] [overrides]``: the effective configuration as TOML."""

from __future__ import annotations

import argparse
import sys

from commcp_runtime.command import config_from_args
from commcp_runtime.config_toml import dump_toml


def main(args: argparse.Namespace, overrides: list[str]) -> int:
    """Print every key of the configuration the same flags would give any command (the
    defaults, then ``--config``, then the overrides); save it and pass it back with
    ``--config`` to rerun with the same settings."""
    sys.stdout.write(dump_toml(config_from_args(args, overrides)))
    return 0
