"""Counts in words for what processes print: "1 answer shared", "2 answers shared"."""

from __future__ import annotations


def counted(n: int, noun: str, plural: str = "") -> str:
    """``n`` and ``noun``, in the plural unless ``n`` is 1 (``plural``, or ``noun`` + "s")."""
    return f"{n} {noun if n == 1 else plural or noun + 's'}"
