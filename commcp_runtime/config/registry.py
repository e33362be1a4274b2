"""Registered variants of a config section (LeRobot's ``ChoiceRegistry``, with stdlib dataclasses).

A section that comes in kinds (the scene's sources, a model role's backends) is a base
dataclass holding the keys every kind has, one of them the *choice key* (``scene.source``,
``models.llm.backend``) that names the kind. Each kind is a subclass registered under its
name, holding only its own keys::

    @dataclass
    class SceneConfig:
        variants: ClassVar[Variants] = Variants("scene", "source", default="procedural")
        source: str = ""  # filled in with the variant's registered name
        seed: int = 0

        def __post_init__(self) -> None:
            self.source = self.variants.settle(self)

    @SceneConfig.variants.register("procedural")
    @dataclass
    class ProceduralScene(SceneConfig):
        size: str = "small"

The config loader (:func:`commcp_runtime.config.build`) picks the subclass that a
section's choice key names (the family's default where it names none) and checks the
section's other keys against that subclass' fields; an unknown name is a ConfigError that
lists the registered ones. A user's package registers its own kinds the same way (the
``plugins`` key imports it in every process before the configuration is read).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from typing import Any, TypeVar

from commcp_runtime.errors import ConfigError

T = TypeVar("T")


class Variants:
    """The registered variants of one section family: a name for each dataclass."""

    def __init__(self, section: str, key: str, default: str) -> None:
        """``section``: how errors name the section (``scene``, ``models.*``); ``key``: the
        choice key; ``default``: the variant a section that sets no choice key gets."""
        self.section, self.key, self.default = section, key, default
        self._classes: dict[str, type[Any]] = {}

    def register(self, name: str) -> Callable[[type[T]], type[T]]:
        """Class decorator: make ``name`` (the choice key's value) build this dataclass."""

        def decorate(cls: type[T]) -> type[T]:
            if not dataclasses.is_dataclass(cls):
                raise TypeError(f"{cls.__name__}: a registered variant must be a dataclass")
            known = self._classes.get(name)
            if known is not None and known is not cls:
                raise ConfigError(f"{self.section}.{self.key}: {name!r} is registered twice")
            self._classes[name] = cls
            return cls

        return decorate

    def unregister(self, name: str) -> None:
        """Forget the kind registered as ``name`` (a test's own kind, once it is done)."""
        self._classes.pop(name, None)

    def names(self) -> list[str]:
        """The registered names, in registration order."""
        return list(self._classes)

    def classes(self) -> list[type[Any]]:
        return list(self._classes.values())

    def get(self, name: str, where: str = "") -> type[Any]:
        """The variant registered as ``name``; ConfigError listing the registered ones."""
        cls = self._classes.get(name)
        if cls is None:
            where = where or f"{self.section}.{self.key}"
            raise ConfigError(f"{where}: no {self.key} {name!r}; registered: {', '.join(self.names())}")
        return cls

    def name_of(self, cls: type[Any]) -> str:
        """The name ``cls`` is registered under; ConfigError when it is none's."""
        for name, known in self._classes.items():
            if known is cls:
                return name
        raise ConfigError(
            f"{self.section}: {cls.__name__} is not a registered {self.key}; registered: {', '.join(self.names())}"
        )

    def settle(self, section: Any) -> str:
        """The choice key's value for ``section`` (an instance of a registered variant):
        its registered name; a different name already set there is a ConfigError."""
        name = self.name_of(type(section))
        given = getattr(section, self.key)
        if given not in ("", name):
            raise ConfigError(f"{self.section}.{self.key}: {type(section).__name__} is {name!r}, not {given!r}")
        return name

    def choose(self, data: Mapping[str, Any], prefix: str) -> type[Any]:
        """The variant a section's ``data`` names with its choice key (``prefix``: the
        section's dotted name and a dot, for errors)."""
        raw = data.get(self.key, self.default)
        name = getattr(raw, "text", raw)  # a command-line override is read as it was typed
        if not isinstance(name, str):
            raise ConfigError(f"{prefix}{self.key}: expected str, got {type(name).__name__} {name!r}")
        return self.get(name, f"{prefix}{self.key}")

    def owners(self, key: str) -> list[str]:
        """The names of the variants that have a field ``key``."""
        return [n for n, cls in self._classes.items() if key in {f.name for f in dataclasses.fields(cls)}]


def variants_of(cls: Any) -> Variants | None:
    """The family a section class belongs to (None: a section of one kind)."""
    found = getattr(cls, "variants", None)
    return found if isinstance(found, Variants) else None


__all__ = ["Variants", "variants_of"]
