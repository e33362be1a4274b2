import sys

from commcp_runtime.cli import main

sys.exit(main(["agent", *sys.argv[1:]]))
