"""What every ``commcp`` process pays before it starts: the command line must not import the
agents' mapping stack (scipy), which the worker, the sim and the launcher never use."""

from __future__ import annotations

import subprocess
import sys

from agents.methods import METHODS as AGENT_METHODS
from commcp_runtime.schema import METHODS


def test_the_schema_names_every_method_the_agents_have_in_their_order() -> None:
    assert tuple(AGENT_METHODS) == METHODS


def test_the_command_line_imports_no_scipy() -> None:
    code = "import sys, commcp_apps.cli; print(sorted(m for m in sys.modules if m.split('.')[0] == 'scipy')[:5])"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True)
    assert out.stdout.strip() == "[]"
