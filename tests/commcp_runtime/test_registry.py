"""Registered kinds of a config section: the registry, and the loader choosing a kind from
a TOML file or an override and checking the section's keys against it."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

import pytest

from commcp_runtime.config import FileScene, OracleModel, ProceduralScene, TransformersModel, load_config
from commcp_runtime.config.registry import Variants
from commcp_runtime.config.toml import dump_toml
from commcp_runtime.errors import ConfigError

FAMILY = Variants("thing", "kind", default="plain")


@dataclass
class Thing:
    variants: ClassVar[Variants] = FAMILY
    kind: str = ""

    def __post_init__(self) -> None:
        self.kind = self.variants.settle(self)


@FAMILY.register("plain")
@dataclass
class Plain(Thing):
    pass


@FAMILY.register("sized")
@dataclass
class Sized(Thing):
    size: int = 1


def test_a_kind_knows_its_name_and_refuses_another() -> None:
    assert Plain().kind == "plain" and Sized(size=3).kind == "sized"
    assert Sized(kind="sized") == Sized()
    with pytest.raises(ConfigError, match=r"thing\.kind: Sized is 'sized', not 'plain'"):
        Sized(kind="plain")
    with pytest.raises(ConfigError, match=r"Thing is not a registered kind; registered: plain, sized"):
        Thing()
    assert FAMILY.choose({}, "thing.") is Plain and FAMILY.choose({"kind": "sized"}, "thing.") is Sized
    assert FAMILY.owners("size") == ["sized"] and FAMILY.names() == ["plain", "sized"]


def test_a_name_is_registered_once_and_only_for_a_dataclass() -> None:
    with pytest.raises(ConfigError, match="'sized' is registered twice"):
        FAMILY.register("sized")(Plain)
    FAMILY.register("sized")(Sized)  # the same class again: no change
    with pytest.raises(TypeError, match="must be a dataclass"):
        FAMILY.register("other")(object)
    with pytest.raises(ConfigError, match=r"thing\.kind: no kind 'big'; registered: plain, sized"):
        FAMILY.choose({"kind": "big"}, "thing.")


def test_the_loader_builds_the_kind_a_file_names(tmp_path: Path) -> None:
    path = tmp_path / "run.toml"
    path.write_text('[scene]\nsource = "file"\npath = "s.json"\n\n[models.vlm]\nbackend = "transformers"\n')
    cfg = load_config(path)
    assert cfg.scene == FileScene(path="s.json") and cfg.models.vlm == TransformersModel()
    assert cfg.models.llm == OracleModel() and load_config(None, []).scene == ProceduralScene()
    path.write_text('[scene]\nsource = "file"\npath = "s.json"\nsize = "large"\n')
    with pytest.raises(ConfigError, match=rf"^{path}: scene\.size: not a key of scene\.source = 'file'"):
        load_config(path)
    path.write_text("[scene]\nsource = 3\n")
    with pytest.raises(ConfigError, match=r"scene\.source: expected str, got int 3"):
        load_config(path)
    back = tmp_path / "back.toml"
    back.write_text(dump_toml(cfg))
    assert load_config(back) == cfg
