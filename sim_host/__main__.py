"""``python -m sim_host ...`` is ``commcp sim ...``."""

import sys

from commcp_runtime.command import run
from sim_host.cli import COMMAND

if __name__ == "__main__":
    sys.exit(run([COMMAND], [COMMAND.name, *sys.argv[1:]]))
