from __future__ import annotations

import subprocess
import sys

import pytest

from commcp_runtime.cli import COMMANDS, build_parser, main

from ..conftest import ROOT


def test_top_level_help_lists_every_command(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    for command in COMMANDS:
        assert command in out


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_every_subcommand_describes_its_options(command: str, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main([command, "--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert "--" in out and "usage: commcp " + command in out


def test_bad_override_is_one_line_error(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["router", "--bogus"]) == 2
    assert "unrecognised argument" in capsys.readouterr().err


def test_console_script_runs_without_torch() -> None:
    code = "import sys, commcp_runtime.cli, commcp_runtime.bus, commcp_runtime.schema; print('torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_parser_builds() -> None:
    assert build_parser().prog == "commcp"
