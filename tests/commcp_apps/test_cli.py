from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from commcp_apps.cli import COMMANDS, build_parser, main
from tests.conftest import ROOT

NAMES = [c.name for c in COMMANDS]


def test_top_level_help_lists_every_command(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    for command in NAMES:
        assert command in out


@pytest.mark.parametrize("command", sorted(NAMES))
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
    code = "import sys, commcp_apps.cli, commcp_runtime.bus, commcp_runtime.schema; print('torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_parser_builds() -> None:
    assert build_parser().prog == "commcp"


def test_the_old_names_still_work_and_say_they_are_deprecated(capsys: pytest.CaptureFixture[str]) -> None:
    for old, new in (("benchmark", "dataset"), ("bench", "eval")):
        with pytest.raises(SystemExit) as exc:
            main([old, "--help"])
        assert exc.value.code == 0
        captured = capsys.readouterr()
        assert f"usage: commcp {new}" in captured.out
        assert f"commcp {old} is now commcp {new}" in captured.err and "deprecated" in captured.err


def test_an_unknown_method_is_one_line_naming_the_methods(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["up", "--method", "best"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "unknown method 'best'" in err and "mmfbe" in err


@pytest.mark.parametrize("bad", ["--robots.count=abc", "--robots.count=1e23", "FILE"])
def test_a_bad_robot_count_is_refused_even_beside_robots(
    bad: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """``--robots 2`` used to hide a bad ``robots.count`` (issue 30): one line, exit 2, nothing started."""
    args = ["up", "--robots", "2", bad]
    if bad == "FILE":
        path = tmp_path / "two.toml"
        path.write_text('[robots]\ncount = "two"\n')
        args = ["up", "--robots", "2", "--config", str(path)]
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "robots.count" in err
