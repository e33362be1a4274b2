"""Every config key is documented in ``--help``; ``config show`` round-trips through ``--config``."""

from __future__ import annotations

import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from commcp_runtime.config import RunConfig, load_config
from commcp_runtime.config.help import MEANING, key_docs
from commcp_runtime.config.toml import dump_toml
from tests.conftest import ROOT


def _commcp(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "commcp_apps", *args], cwd=ROOT, capture_output=True, text=True, timeout=120
    )


def test_every_config_key_has_one_line_of_meaning_and_no_line_is_stale() -> None:
    keys = {d.key for d in key_docs()}
    assert not sorted(keys - set(MEANING)), "keys without a line in config_help.MEANING"
    assert not sorted(set(MEANING) - keys), "MEANING lines for keys that no longer exist"
    assert all(MEANING[k] and "\n" not in MEANING[k] for k in keys)


@pytest.mark.parametrize(
    ("command", "sections"),
    [
        (["up"], None),
        (["eval", "run"], None),
        (["agent"], ("agent", "time", "models", "conformal", "rerun", "bus")),
        (["sim"], ("scene", "robots", "camera", "sim", "time", "agent", "models", "rerun", "output", "bus")),
        (["worker"], ("models", "bus")),
    ],
)
def test_help_names_every_key_of_the_sections_a_command_reads(
    command: list[str], sections: tuple[str, ...] | None
) -> None:
    proc = _commcp(*command, "--help")
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    for doc in key_docs(sections):
        [line] = [x for x in lines if x.split()[:2] == [doc.key, doc.type]]
        assert doc.default in line and doc.meaning[:20] in line
    if sections is not None:
        others = {d.key for d in key_docs()} - {d.key for d in key_docs(sections)}
        assert not [x for x in lines if x.startswith("  ") and x.split()[0] in others]


def test_config_show_round_trips_through_config(tmp_path: Path) -> None:
    overrides = ["--agent.tau2=3.5", "--bus.connect=tcp/127.0.0.1:7447,tcp/127.0.0.1:7448", "--scene.size=large"]
    first = _commcp("config", "show", *overrides, "--seed", "7")
    assert first.returncode == 0, first.stderr
    saved = tmp_path / "run.toml"
    saved.write_text(first.stdout)
    again = _commcp("config", "show", "--config", str(saved))
    assert again.returncode == 0 and again.stdout == first.stdout
    cfg = load_config(saved)
    assert cfg.agent.tau2 == 3.5 and cfg.seed == 7 and cfg.bus.connect == ("tcp/127.0.0.1:7447", "tcp/127.0.0.1:7448")
    assert load_config(None, [o[2:] for o in overrides] + ["seed=7"]) == cfg


def test_config_show_takes_the_flags_of_up() -> None:
    shown = _commcp("config", "show", "--robots=3", "--method", "mmfbe", "--rerun", "save", "x.rrd", "-v")
    assert shown.returncode == 0, shown.stderr
    cfg = tomllib.loads(shown.stdout)
    assert cfg["robots"]["count"] == 3 and cfg["agent"]["method"] == "mmfbe" and cfg["rerun"]["target"] == "x.rrd"


def test_the_default_configuration_dumps_and_loads_back_equal(tmp_path: Path) -> None:
    path = tmp_path / "default.toml"
    path.write_text(dump_toml(RunConfig()))
    assert load_config(path) == RunConfig()


@pytest.mark.parametrize("command", [["config", "show"], ["up"], ["sim"]])
def test_a_missing_config_file_is_one_line_and_exit_2(command: list[str], tmp_path: Path) -> None:
    proc = _commcp(*command, "--config", str(tmp_path / "nope.toml"))
    assert proc.returncode == 2
    assert len(proc.stderr.strip().splitlines()) == 1 and "nope.toml" in proc.stderr, proc.stderr
