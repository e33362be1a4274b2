"""Bad config TOML and thresholds files: one line "<path>: <problem>", exit code 2, for
``commcp sim``, ``agent``, ``up`` and ``demo``; and what ``up`` shows when a child's input
is bad."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest

from agents.conformal import Thresholds
from commcp_apps.preflight import check_run_inputs
from commcp_runtime.config import load_config
from commcp_runtime.errors import CommCPError, ConfigError

from .bad_files import COMMON_KINDS, assert_one_line_error, run_commcp, write_bad

# --- config TOML --------------------------------------------------------------------------

CONFIG_TEXT = {
    "invalid-toml": ("[agent\n", "invalid TOML"),
    "truncated": ('[scene]\nsource = "fi', "invalid TOML"),
    "wrong-type": ('[agent]\ntau2 = "ten"\n', "agent.tau2: expected float"),
    "unknown-key": (
        '[scene]\npaht = "x.json"\n',
        "scene.paht: unknown key (did you mean scene.path? a key of file, mesh)",
    ),
    "unknown-section": ("[scenes]\nsize = 'small'\n", "scenes: unknown key"),
    "bad-value": ("[time]\nspeed = -1\n", "time.speed: > 0 m/s"),
    "section-as-value": ("scene = 3\n", "scene: is a section"),
    "list-of-numbers": ("[bus]\nconnect = [1, 2]\n", "bus.connect: expected a list of strings"),
}
CONFIG_KINDS = ("missing", "directory", "garbage-bytes", *CONFIG_TEXT)
CONFIG_REASONS = {"missing": "no such config file", "directory": "is a directory", "garbage-bytes": "not UTF-8"}


def bad_config(folder: Path, kind: str) -> tuple[Path, str]:
    if kind in CONFIG_TEXT:
        text, reason = CONFIG_TEXT[kind]
        path = folder / "run.toml"
        path.write_text(text)
        return path, reason
    return write_bad(folder, "run.toml", kind, ""), CONFIG_REASONS[kind]


@pytest.mark.parametrize("kind", CONFIG_KINDS)
def test_a_bad_config_file_is_one_line_naming_it(tmp_path: Path, kind: str) -> None:
    path, reason = bad_config(tmp_path, kind)
    with pytest.raises(ConfigError) as info:
        load_config(path)
    message = str(info.value)
    assert message.startswith(f"{path}: ") and reason in message and "\n" not in message, message


def test_an_override_error_names_the_key_not_the_file(tmp_path: Path) -> None:
    path = tmp_path / "run.toml"
    path.write_text("[robots]\ncount = 3\n")
    with pytest.raises(ConfigError) as info:
        load_config(path, ["robots.count=100"])
    assert str(info.value).startswith("robots.count: ")
    with pytest.raises(ConfigError) as info:
        load_config(path, ["camera.width=3"])
    assert str(info.value).startswith("camera.width/height: ")
    with pytest.raises(ConfigError) as info:  # the file's own bad value, with a good override
        path.write_text("[camera]\nwidth = 3\n")
        load_config(path, ["robots.count=2"])
    assert str(info.value).startswith(f"{path}: camera.width/height: ")
    path.write_text("scene = 3\n")  # a value in the file where an override sets a key inside
    with pytest.raises(ConfigError) as info:
        load_config(path, ["scene.size=small"])
    assert str(info.value).startswith(f"{path}: scene: is a section")


COMMANDS = {"sim": ("sim",), "agent": ("agent", "--robot", "r0"), "up": ("up",), "demo": ("demo", "--oracle-llm")}


def _cases() -> list[object]:
    """Every (command, kind) pair; the fast lane has each kind once, the commands in turn."""
    names = list(COMMANDS)
    out: list[object] = []
    for i, kind in enumerate(CONFIG_KINDS):
        for j, command in enumerate(names):
            fast = j == i % len(names)
            out.append((command, kind) if fast else pytest.param(command, kind, marks=pytest.mark.slow))
    return out


@pytest.mark.parametrize("command, kind", _cases())
def test_commcp_with_a_bad_config_file(tmp_path: Path, command: str, kind: str) -> None:
    path, reason = bad_config(tmp_path, kind)
    line = assert_one_line_error(run_commcp(*COMMANDS[command], "--config", str(path)), path)
    assert reason in line and line.startswith(f"commcp {command}: error: ")


# --- thresholds files ---------------------------------------------------------------------

GOOD_THRESHOLDS = Thresholds(a=0.6, b=0.8, eps1_a=0.4, eps1_b=0.18, n_a=10, n_b=12, model="oracle", backend="oracle")


def _thresholds_json(**changes: object) -> str:
    data = {"format": "commcp.Thresholds/2", **GOOD_THRESHOLDS.__dict__, **changes}
    return json.dumps({k: v for k, v in data.items() if v is not None})


THRESHOLD_TEXT = {
    "other-format": (_thresholds_json(format="commcp.Other/1"), "not a commcp.Thresholds/2 thresholds file"),
    "old-format": (_thresholds_json(format="commcp.Thresholds/1"), "an old commcp.Thresholds/1 thresholds file"),
    "missing-field": (_thresholds_json(b=None), "missing b"),
    "unknown-field": (_thresholds_json(c=0.3), "unknown field(s) c"),
    "wrong-type": (_thresholds_json(a="0.6"), "a must be a number, got '0.6'"),
    "bool-for-number": (_thresholds_json(n_a=True), "n_a must be an integer"),
    "infinite": (_thresholds_json(a=1e999).replace("Infinity", "1e999"), "a must be a number, got inf"),
    "out-of-range": (_thresholds_json(a=1.5), "thresholds must lie in [0, 1]"),
}
THRESHOLD_KINDS = (*COMMON_KINDS, *THRESHOLD_TEXT)
THRESHOLD_REASONS = {
    "missing": "no such thresholds file",
    "directory": "is a directory",
    "empty": "is empty",
    "garbage-bytes": "not UTF-8",
    "text": "invalid JSON",
    "truncated": "invalid JSON",
    "json-list": "expected a JSON object, got a JSON list",
    "nan": "NaN",
}


def bad_thresholds(folder: Path, kind: str) -> tuple[Path, str]:
    if kind in THRESHOLD_TEXT:
        text, reason = THRESHOLD_TEXT[kind]
        path = folder / "th.json"
        path.write_text(text)
        return path, reason
    return write_bad(folder, "th.json", kind, _thresholds_json()), THRESHOLD_REASONS[kind]


@pytest.mark.parametrize("kind", THRESHOLD_KINDS)
def test_a_bad_thresholds_file_is_one_line_naming_it(tmp_path: Path, kind: str) -> None:
    path, reason = bad_thresholds(tmp_path, kind)
    for load in (
        lambda: Thresholds.load(path),
        lambda: check_run_inputs(load_config(None, [f"conformal.thresholds={path}"])),
    ):
        with pytest.raises(CommCPError) as info:
            load()
        message = str(info.value)
        assert "\n" not in message, message
        if kind == "missing" and "method commcp needs" in message:  # the agent's own check first
            assert f"{path} does not exist. Make one with: commcp calibrate" in message, message
        else:
            assert f"{path}: " in message and reason in message, message


def test_the_pre_flight_passes_good_inputs_and_skips_thresholds_a_method_does_not_use(tmp_path: Path) -> None:
    path = tmp_path / "th.json"
    path.write_text(_thresholds_json())
    check_run_inputs(load_config(None, [f"conformal.thresholds={path}"]))
    check_run_inputs(load_config(None, [f"conformal.thresholds={tmp_path / 'none.json'}", "agent.method=mmfbe"]))
    with pytest.raises(CommCPError, match="does not exist"):
        check_run_inputs(load_config(None, [f"conformal.thresholds={tmp_path / 'none.json'}"]))


# --- bad input under `commcp up`: checked before any process starts --------------------


def assert_up_error(done: subprocess.CompletedProcess[str], path: Path, command: str) -> str:
    """``up`` / ``demo`` exit 2 with one line naming ``path``, no traceback, no child started."""
    output = done.stdout + done.stderr
    assert "Traceback" not in output, output
    assert done.returncode == 2, output
    lines = [line for line in output.splitlines() if f"{path}: " in line]
    assert len(lines) == 1 and lines[0].startswith(f"commcp {command}: error: "), output
    assert "[sim]" not in output and "[r0]" not in output, output
    return lines[0]


@pytest.mark.parametrize("command", ["up", pytest.param("demo", marks=pytest.mark.slow)])
def test_up_refuses_a_bad_scene_before_it_starts_anything(tmp_path: Path, command: str) -> None:
    path = write_bad(tmp_path, "scene.json", "truncated", '{"format": "commcp-scene/1", "rooms": []}')
    done = run_commcp(*COMMANDS[command], "--scene.source=file", f"--scene.path={path}")
    assert "invalid JSON" in assert_up_error(done, path, command)


def test_up_refuses_a_bad_thresholds_file_before_it_starts_anything(tmp_path: Path) -> None:
    path, reason = bad_thresholds(tmp_path, "wrong-type")
    done = run_commcp("up", "--robots", "1", f"--conformal.thresholds={path}")
    assert reason in assert_up_error(done, path, "up")
