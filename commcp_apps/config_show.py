"""``commcp config show [--config FILE] [overrides]``: the effective configuration as TOML."""

from __future__ import annotations

import argparse
import sys

from commcp_apps.up import up_config
from commcp_runtime.config.toml import dump_toml


def main(args: argparse.Namespace, overrides: list[str]) -> int:
    """Print every key of the configuration the same flags would give any command (the
    defaults, then ``--config``, then the overrides, then ``up``'s own flags such as
    ``--robots 3``); save it and pass it back with ``--config`` to rerun with the same settings."""
    sys.stdout.write(dump_toml(up_config(args, overrides)))
    return 0
