"""``python -m commcp_apps ...`` is ``commcp ...``."""

import sys

from commcp_apps.cli import main

if __name__ == "__main__":
    sys.exit(main())
