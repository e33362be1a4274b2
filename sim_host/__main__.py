import sys

from commcp_runtime.cli import main

sys.exit(main(["sim", *sys.argv[1:]]))
