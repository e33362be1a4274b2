"""``python -m inference_worker ...`` is ``commcp worker ...``."""

import sys

from commcp_runtime.command import run
from inference_worker.cli import COMMAND

if __name__ == "__main__":
    sys.exit(run([COMMAND], [COMMAND.name, *sys.argv[1:]]))
