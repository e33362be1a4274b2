"""A model backend registered from a user's package: its kind's keys are config keys, and
the worker builds it from the typed model configuration (``backend_options``)."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from commcp_runtime.config import ModelConfig, load_config
from commcp_runtime.errors import ConfigError
from inference_worker.backends import base
from inference_worker.backends.base import ChoiceItem, create_backend
from tests.fakes.plugins import user_module

USER_MODULE = '''
from dataclasses import dataclass
from typing import Any

from commcp_runtime.config.variants import ModelConfig
from inference_worker.backends import register_backend


@dataclass
class FirstModel(ModelConfig):
    """Puts all of the probability on option number ``pick``."""

    pick: int = 0

    def backend_options(self) -> dict[str, Any]:
        return {"name": self.name, "pick": self.pick}


@register_backend("first", config=FirstModel)
class FirstBackend:
    is_oracle = False

    def __init__(self, name: str, pick: int) -> None:
        self.name, self.pick = name, pick

    def choice_batch(self, items):
        return [[1.0 if i == self.pick else 0.0 for i in range(len(it.options))] for it in items]

    def generate_batch(self, items):
        return ["" for _ in items]
'''
MODULE = "user_first_backend"


def _unregister() -> None:
    ModelConfig.variants.unregister("first")
    base._REGISTRY.pop("first", None)


@pytest.fixture
def user_package(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[Path]:
    with user_module(tmp_path, monkeypatch, MODULE, USER_MODULE, _unregister) as folder:
        yield folder


def test_a_registered_backend_is_built_from_its_configuration(user_package: Path) -> None:
    with pytest.raises(ConfigError, match=r"models\.llm\.backend: no backend 'first'; registered: oracle, tra"):
        load_config(None, ["models.llm.backend=first"])
    cfg = load_config(None, [f"plugins={MODULE}", "models.llm.backend=first", "models.llm.pick=1"])
    model = cfg.models.llm
    assert model.backend == "first" and model.backend_options() == {"name": "oracle", "pick": 1}
    with pytest.raises(ConfigError, match=r"models\.vlm\.pick: not a key of models\.vlm\.backend = 'oracle'"):
        load_config(None, [f"plugins={MODULE}", "models.vlm.pick=1"])
    backend = create_backend(model.backend, **model.backend_options())
    assert backend.choice_batch([ChoiceItem(messages=(("user", "A or B?"),), options=("A", "B"))]) == [[0.0, 1.0]]
