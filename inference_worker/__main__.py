"""``python -m inference_worker ...`` is ``commcp worker ...``."""

import sys

from commcp_runtime.cli import main

if __name__ == "__main__":
    sys.exit(main(["worker", *sys.argv[1:]]))
