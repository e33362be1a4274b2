"""``python -m agents ...`` is ``commcp agent ...``."""

import sys

from agents.cli import COMMAND
from commcp_runtime.command import run

if __name__ == "__main__":
    sys.exit(run([COMMAND], [COMMAND.name, *sys.argv[1:]]))
