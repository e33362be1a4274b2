"""Typed run configuration: TOML file + dotted overrides, checked on load.

One :class:`RunConfig` describes a run: scene, robots, camera, time model, method switches,
models, conformal calibration, bus and visualisation. Every section is a dataclass whose
``__post_init__`` checks its values (:mod:`commcp_runtime.config.sections`; the ``[bus]``
section is :class:`~commcp_runtime.config.bus.BusConfig`, what the bus opens with);
:func:`load_config` rejects unknown keys and bad values with a
:class:`~commcp_runtime.errors.ConfigError` that names the key.

Overrides are ``section.key=value`` strings (the CLI accepts ``--agent.tau2=10``). A section
of registered kinds (``scene``, ``models.*``; :mod:`commcp_runtime.config.registry`) is built as
the kind its choice key names, and its other keys are checked against that kind's fields;
the modules the ``plugins`` key names are imported first (they register kinds of their own).
"""

from __future__ import annotations

import copy
import dataclasses
import difflib
import fnmatch
import importlib
import tomllib
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from commcp_runtime.config.bus import BusConfig
from commcp_runtime.config.registry import variants_of
from commcp_runtime.config.sections import (
    AgentConfig,
    CameraConfig,
    ConformalConfig,
    OutputConfig,
    RerunConfig,
    RobotsConfig,
    SimConfig,
    SuperviseConfig,
    TimeConfig,
    config_fields,
    need,
)
from commcp_runtime.config.variants import (
    ModelsConfig,
    ProceduralScene,
    SceneConfig,
)
from commcp_runtime.errors import CommCPError, ConfigError
from commcp_runtime.inputs import read_text_file


@dataclass
class RunConfig:
    run: str = "run0"
    seed: int = 0
    # Modules every process imports before it reads the rest of the configuration: a user's
    # package that registers its own scene sources or model backends (docs/architecture.md).
    plugins: tuple[str, ...] = ()
    scene: SceneConfig = field(default_factory=ProceduralScene)
    robots: RobotsConfig = field(default_factory=RobotsConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)
    sim: SimConfig = field(default_factory=SimConfig)
    time: TimeConfig = field(default_factory=TimeConfig)
    agent: AgentConfig = field(default_factory=AgentConfig)
    models: ModelsConfig = field(default_factory=ModelsConfig)
    conformal: ConformalConfig = field(default_factory=ConformalConfig)
    bus: BusConfig = field(default_factory=BusConfig)
    rerun: RerunConfig = field(default_factory=RerunConfig)
    supervise: SuperviseConfig = field(default_factory=SuperviseConfig)
    output: OutputConfig = field(default_factory=OutputConfig)

    def __post_init__(self) -> None:
        from commcp_runtime.keys import check_chunk

        try:
            check_chunk(self.run, "run id")
        except Exception as exc:
            raise ConfigError(f"run: {exc}") from None
        need(0 <= self.seed < 2**63, "seed", f"0..2^63, got {self.seed}")
        need(
            self.agent.perception != "vlm" or self.models.vlm.backend != "oracle",
            "agent.perception",
            "vlm needs a real VLM (models.vlm.backend = transformers): the oracle backend reads the sim's "
            "ground truth and cannot perceive an image",
        )


# --- loading ------------------------------------------------------------------------------

# Keys that existed once, with what replaced them (a targeted hint beats a close match).
RETIRED_KEYS: dict[str, str] = {
    "conformal.eps1": "replaced by conformal.eps1_a (option A, default 0.4) and conformal.eps1_b "
    "(option B, default 0.18): each option has its own miscoverage",
}


def load_config(path: str | Path | None = None, overrides: list[str] | tuple[str, ...] = ()) -> RunConfig:
    """Read a TOML file (optional), apply ``key.sub=value`` overrides, check everything.

    Errors are ConfigErrors of one line; a problem in the file names it, as
    ``"<path>: <key>: <problem>"`` (missing, unreadable, invalid TOML, unknown keys, wrong
    types or values), a problem in an override names the key alone.
    """
    data: dict[str, Any] = {}
    if path is not None:
        data = read_config_file(path)
    set_by_overrides = [_apply_override(data, item, path) for item in overrides]
    try:
        import_plugins(data.get("plugins", ()))
        config: RunConfig = build(RunConfig, data)
    except ConfigError as exc:
        if path is None or _names_any(str(exc), set_by_overrides):
            raise
        raise ConfigError(f"{path}: {exc}") from None
    return config


def read_config_file(path: str | Path) -> dict[str, Any]:
    """The TOML table of a configuration file; ConfigError "<path>: <problem>"."""
    try:
        text = read_text_file(path, "config")
    except CommCPError as exc:
        raise ConfigError(str(exc)) from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not a config file (invalid TOML: {exc})") from None


def import_plugins(value: Any) -> None:
    """Import the modules the ``plugins`` key names (each registers its variants once)."""
    modules = _convert(value, tuple[str, ...], "plugins")
    for module in modules:
        try:
            importlib.import_module(module)
        except ImportError as exc:
            raise ConfigError(f"plugins: cannot import {module!r} ({exc})") from None


def _names_any(message: str, keys: list[str]) -> bool:
    """Whether an error message is about one of ``keys``, a key inside one of them or a
    section holding one ("camera.width/height" and "models.*.name" name several keys)."""
    subject = message.partition(": ")[0]
    section, _, names = subject.rpartition(".")
    subjects = [f"{section}.{n}" if section else n for n in names.split("/")]
    return any(
        fnmatch.fnmatchcase(key, s) or key.startswith(s + ".") or s.startswith(key + ".")
        for key in keys
        for s in subjects
    )


def _apply_override(data: dict[str, Any], item: str, path: str | Path | None = None) -> str:
    """Set ``item`` (``key.sub=value``) in ``data`` (read from ``path``, if any); returns
    the dotted key."""
    text = item[2:] if item.startswith("--") else item
    key, sep, raw = text.partition("=")
    if not sep or not key:
        raise ConfigError(f"override {item!r}: expected section.key=value")
    parts = key.split(".")
    target = data
    for i, part in enumerate(parts[:-1]):
        nxt = target.setdefault(part, {})
        if not isinstance(nxt, dict):
            where = ".".join(parts[: i + 1])
            if path is not None and not isinstance(nxt, _RawOverride):
                raise ConfigError(
                    f"{path}: {where}: is a section; set its keys as {where}.<key>=... (override {item!r} sets one)"
                )
            raise ConfigError(f"override {item!r}: {part} is not a section")
        target = nxt
    target[parts[-1]] = _RawOverride(raw)
    return key


@dataclass(frozen=True)
class _RawOverride:
    """A command-line string, converted by the field's type when the config is built."""

    text: str


def build(cls: type[Any], data: dict[str, Any], prefix: str = "") -> Any:
    """Build dataclass ``cls`` from nested ``data``, rejecting unknown keys."""
    family = variants_of(cls)
    if family is not None:  # a section of registered kinds: the one its choice key names
        cls = family.choose(data, prefix)
    hints = typing.get_type_hints(cls)
    names = [f.name for f in config_fields(cls)]
    for key in data:
        if f"{prefix}{key}" in RETIRED_KEYS:
            raise ConfigError(f"{prefix}{key}: {RETIRED_KEYS[prefix + key]}")
        if key not in names:
            raise ConfigError(_unknown_key(cls, key, names, prefix))
    kwargs = {k: _convert(v, hints[k], f"{prefix}{k}") for k, v in data.items()}
    try:
        return cls(**kwargs)
    except TypeError as exc:
        raise ConfigError(f"{prefix or 'config'}: {exc}") from None


def _unknown_key(cls: type[Any], key: str, names: list[str], prefix: str) -> str:
    """Why ``key`` is no key of section ``cls``: a close match, or the kinds that have it."""
    family = variants_of(cls)
    if family is not None and family.owners(key):
        chosen = family.name_of(cls)
        owners = ", ".join(family.owners(key))
        return (
            f"{prefix}{key}: not a key of {prefix}{family.key} = {chosen!r} (a key of {owners}); "
            f"known: {', '.join(names)}"
        )
    others = sorted({f.name for kind in family.classes() for f in config_fields(kind)} - set(names)) if family else []
    close = difflib.get_close_matches(key, [*names, *others], n=1)
    hint = f" (did you mean {prefix}{close[0]}?)" if close else ""
    if close and family is not None and close[0] in others:
        hint = f" (did you mean {prefix}{close[0]}? a key of {', '.join(family.owners(close[0]))})"
    return f"{prefix}{key}: unknown key{hint}; known: {', '.join(names)}"


def _convert(value: Any, tp: Any, key: str) -> Any:
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise ConfigError(f"{key}: is a section; set its keys as {key}.<key>=...")
        return build(tp, value, f"{key}.")  # type: ignore[arg-type]
    if typing.get_origin(tp) is typing.Literal:  # a state's name: a string, checked by its section
        tp = str
    if isinstance(value, _RawOverride):
        return _parse_text(value.text, tp, key)
    return _check_type(value, tp, key)


def _parse_text(text: str, tp: Any, key: str) -> Any:
    try:
        if tp is bool:
            lowered = text.strip().lower()
            if lowered not in ("true", "false", "1", "0", "yes", "no", "on", "off"):
                raise ValueError(text)
            return lowered in ("true", "1", "yes", "on")
        if tp is int:
            return int(text)
        if tp is float:
            return float(text)
        if typing.get_origin(tp) is tuple:
            return tuple(s.strip() for s in text.split(",") if s.strip())
        return text
    except ValueError:
        raise ConfigError(f"{key}: cannot read {text!r} as {getattr(tp, '__name__', tp)}") from None


def _check_type(value: Any, tp: Any, key: str) -> Any:
    if typing.get_origin(tp) is tuple:
        if isinstance(value, str):
            value = [value]
        if not isinstance(value, list | tuple) or not all(isinstance(v, str) for v in value):
            raise ConfigError(f"{key}: expected a list of strings, got {value!r}")
        return tuple(value)
    if tp is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if tp in (bool, int, float, str) and (type(value) is not tp):
        raise ConfigError(f"{key}: expected {tp.__name__}, got {type(value).__name__} {value!r}")
    return value


def to_dict(config: Any) -> dict[str, Any]:
    """A plain nested dict of the config keys (for results records and logs)."""
    return {f.name: _plain(getattr(config, f.name)) for f in config_fields(config)}


def _plain(value: Any) -> Any:
    return to_dict(value) if dataclasses.is_dataclass(value) else copy.deepcopy(value)


def to_overrides(config: RunConfig) -> list[str]:
    """``key=value`` strings that rebuild ``config`` (to hand a config to a child process)."""
    out: list[str] = []

    def walk(obj: Any, prefix: str) -> None:
        for f in config_fields(obj):
            value = getattr(obj, f.name)
            if dataclasses.is_dataclass(value):
                walk(value, f"{prefix}{f.name}.")
            elif isinstance(value, tuple):
                out.append(f"{prefix}{f.name}={','.join(value)}")
            else:
                out.append(f"{prefix}{f.name}={value}")

    walk(config, "")
    return out
