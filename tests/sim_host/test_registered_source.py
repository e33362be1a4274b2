"""A scene source registered from a user's package (a module outside the project's packages,
imported through the ``plugins`` key) goes through config parsing and the sim's loading."""

from __future__ import annotations

import subprocess
import sys
import tomllib
from collections.abc import Iterator
from pathlib import Path

import pytest

from commcp_runtime.config import SceneConfig, load_config
from commcp_runtime.config.help import key_docs
from commcp_runtime.config.toml import dump_toml
from commcp_runtime.errors import CommCPError, ConfigError
from sim_host import loading
from sim_host.loading import load_world
from tests.conftest import ROOT
from tests.fakes.plugins import user_module

# What a user writes in a package of their own: a kind of scene with its own key, and the
# world source that builds it (here a procedural household whose size class is its key).
USER_MODULE = """
from dataclasses import dataclass

from commcp_runtime.config.variants import SceneConfig
from sim_host.loading import register_source
from sim_host.sources import WorldModel, box_world
from sim_host.world import generate_scene


@dataclass
class HouseScene(SceneConfig):
    house: str = "small"


def build(scene: HouseScene) -> WorldModel:
    return box_world("house", generate_scene(scene.seed, size_class=scene.house))


register_source("house", build, HouseScene)
"""
MODULE = "user_house_source"


def _unregister() -> None:
    SceneConfig.variants.unregister("house")
    loading.SOURCES.pop("house", None)


@pytest.fixture
def user_package(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[Path]:
    """The user's module on ``sys.path``; its registrations undone afterwards."""
    with user_module(tmp_path, monkeypatch, MODULE, USER_MODULE, _unregister) as folder:
        yield folder


def test_a_registered_source_runs_through_config_and_loading(user_package: Path) -> None:
    with pytest.raises(ConfigError, match=r"scene\.source: no source 'house'; registered: procedural, file, mesh"):
        load_config(None, ["scene.source=house"])
    cfg = load_config(None, [f"plugins={MODULE}", "scene.source=house", "scene.house=medium", "scene.seed=2"])
    assert type(cfg.scene).__name__ == "HouseScene" and cfg.scene.source == "house" and cfg.plugins == (MODULE,)
    world = load_world(cfg)
    same = load_world(load_config(None, ["scene.size=medium", "scene.seed=2"]))
    assert world.model.source == "house" and world.scene == same.scene
    assert world.questions == same.questions and world.starts == same.starts
    again = user_package / "run.toml"
    again.write_text(dump_toml(cfg))
    assert tomllib.loads(again.read_text())["scene"] == {"source": "house", "seed": 2, "house": "medium"}
    assert load_config(again) == cfg
    assert "scene.house" in {d.key for d in key_docs()}


def test_a_registered_source_checks_its_own_keys(user_package: Path) -> None:
    plugin = f"plugins={MODULE}"
    with pytest.raises(ConfigError, match=r"scene\.size: not a key of scene\.source = 'house' \(a key of procedural\)"):
        load_config(None, [plugin, "scene.source=house", "scene.size=large"])
    with pytest.raises(ConfigError, match=r"scene\.house: not a key of scene\.source = 'procedural' \(a key of ho"):
        load_config(None, [plugin, "scene.house=large"])
    with pytest.raises(ConfigError, match=r"registered: procedural, file, mesh, house"):
        load_config(None, [plugin, "scene.source=houses"])
    with pytest.raises(ConfigError, match=r"plugins: cannot import 'no_such_user_module'"):
        load_config(None, ["plugins=no_such_user_module"])


def test_a_source_needs_a_registered_kind() -> None:
    with pytest.raises(ConfigError, match=r"scene\.source: no source 'unkinded'"):
        loading.register_source("unkinded", lambda scene: loading.build_world(scene))
    assert "unkinded" not in loading.SOURCES
    with pytest.raises(CommCPError, match="no world source 'maze'"):
        loading.build_world(_Maze())


class _Maze(SceneConfig):
    """A kind the config knows but no world source serves (the sim's own error)."""

    def __init__(self) -> None:  # no registration needed to reach build_world's lookup
        self.source, self.seed = "maze", 0


def test_every_process_imports_the_plugins_it_is_given(user_package: Path) -> None:
    """``commcp config show`` (as the sim, agents and workers read it) with ``--plugins``."""
    shown = subprocess.run(
        [sys.executable, "-m", "commcp_apps", "config", "show", "--plugins", MODULE, "--scene.source=house"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
        env={"PYTHONPATH": f"{ROOT}:{user_package}", "PATH": "/usr/bin:/bin"},
        check=False,
    )
    assert shown.returncode == 0, shown.stderr
    data = tomllib.loads(shown.stdout)
    assert data["plugins"] == [MODULE] and data["scene"] == {"source": "house", "seed": 0, "house": "small"}
