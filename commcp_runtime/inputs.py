"""Reading the files a user points a command at, with one-line errors.

Every reader raises :class:`~commcp_runtime.errors.CommCPError` of the form
``"<path>: <problem>"`` (missing, a directory, unreadable, not UTF-8, empty, not JSON),
which every ``commcp`` command prints as one line and exits with code 2.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from commcp_runtime.errors import CommCPError


def read_text_file(path: str | Path, what: str) -> str:
    """A UTF-8 text file's contents; ``what`` names the kind of file in the error."""
    try:
        return Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        raise CommCPError(f"{path}: no such {what} file") from None
    except IsADirectoryError:
        raise CommCPError(f"{path}: is a directory, expected a {what} file") from None
    except UnicodeDecodeError:
        raise CommCPError(f"{path}: not a {what} file (not UTF-8 text)") from None
    except OSError as exc:
        raise CommCPError(f"{path}: cannot read the {what} file ({exc.strerror or exc})") from None


def read_json_file(path: str | Path, what: str) -> Any:
    """The JSON value of a file (NaN and Infinity refused)."""
    text = read_text_file(path, what)
    if not text.strip():
        raise CommCPError(f"{path}: the {what} file is empty")
    try:
        return json.loads(text, parse_constant=_refuse_constant)
    except json.JSONDecodeError as exc:
        raise CommCPError(
            f"{path}: not a {what} file (invalid JSON: {exc.msg} at line {exc.lineno}, column {exc.colno})"
        ) from None
    except ValueError as exc:  # a NaN / Infinity constant, or a number too long to convert
        raise CommCPError(f"{path}: not a {what} file ({exc})") from None
    except RecursionError:
        raise CommCPError(f"{path}: not a {what} file (JSON nested too deeply)") from None


def _refuse_constant(name: str) -> Any:
    raise ValueError(f"{name} is not a JSON number")
