"""A user's package for the registration tests: a module written to a folder on ``sys.path``
(outside the project's packages), imported through the ``plugins`` key."""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest


@contextmanager
def user_module(
    folder: Path, monkeypatch: pytest.MonkeyPatch, name: str, source: str, undo: Callable[[], None]
) -> Iterator[Path]:
    """Module ``name`` with ``source`` importable from ``folder``; afterwards it is forgotten
    and ``undo`` takes back what it registered."""
    (folder / f"{name}.py").write_text(source)
    monkeypatch.syspath_prepend(str(folder))
    try:
        yield folder
    finally:
        sys.modules.pop(name, None)
        undo()
