"""A run configuration as TOML (``commcp config show``), which ``--config`` reads back.

Only what a configuration holds is written: strings, integers, floats, booleans and lists of
strings, grouped in one table per section (``[models.llm]`` for nested ones).
"""

from __future__ import annotations

import json
from typing import Any

from commcp_runtime.config import RunConfig, to_dict


def dump_toml(config: RunConfig) -> str:
    """Every config key of ``config``; ``load_config`` of the text gives ``config`` back."""
    lines: list[str] = []
    _table(to_dict(config), [], lines)
    return "\n".join(lines).strip() + "\n"


def _table(data: dict[str, Any], path: list[str], lines: list[str]) -> None:
    scalars = {k: v for k, v in data.items() if not isinstance(v, dict)}
    if path and scalars:
        lines += ["", f"[{'.'.join(path)}]"]
    lines += [f"{key} = {_value(value)}" for key, value in scalars.items()]
    for key, value in data.items():
        if isinstance(value, dict):
            _table(value, [*path, key], lines)


def _value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)  # a JSON string is a TOML basic string
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_value(v) for v in value) + "]"
    raise TypeError(f"no TOML form for {value!r}")
