"""Zenoh key expressions, as far as the project uses them: ``/``-separated chunks where a
chunk ``*`` stands for exactly one chunk and ``**`` for any number of chunks, none
included; a chunk starting with ``@`` is verbatim (only the same chunk matches it, never a
wildcard). ``$*`` (a wildcard inside a chunk) is not supported.

Publications, queries and liveliness reach a subscriber, queryable or watcher whose key
expression *intersects* theirs (some key belongs to both): :func:`intersects`, checked
against Zenoh's own ``KeyExpr.intersects`` by tests/fakes/test_keyexpr.py.
"""

from __future__ import annotations

from functools import lru_cache

FORBIDDEN = "#?$"


def check(key: str) -> tuple[str, ...]:
    """The chunks of ``key``; ValueError where Zenoh would refuse it (an empty chunk, a
    leading or trailing ``/``, ``#``, ``?`` or ``$``, a ``*`` inside a chunk, a non-canonical
    ``**/**``, ``**/*``)."""
    chunks = tuple(key.split("/"))
    for i, chunk in enumerate(chunks):
        if not chunk:
            raise ValueError(f"invalid key expression {key!r}: empty chunk")
        if any(c in chunk for c in FORBIDDEN):
            raise ValueError(f"invalid key expression {key!r}: one of {FORBIDDEN!r} (or $*, not supported here)")
        if "*" in chunk and chunk not in ("*", "**"):
            raise ValueError(f"invalid key expression {key!r}: '*' inside a chunk")
        if chunk == "**" and i + 1 < len(chunks) and chunks[i + 1] in ("*", "**"):
            raise ValueError(f"invalid key expression {key!r}: not canonical ({chunk}/{chunks[i + 1]})")
    return chunks


def intersects(a: str, b: str) -> bool:
    """Whether some key belongs to both key expressions."""
    return _meet(check(a), check(b))


def _wild(chunk: str) -> bool:
    return chunk in ("*", "**")


def _chunk_meets(x: str, y: str) -> bool:
    """One chunk against one chunk, neither of them ``**``."""
    if x == y:
        return True
    if x == "*":
        return not y.startswith("@")
    if y == "*":
        return not x.startswith("@")
    return False


@lru_cache(maxsize=4096)
def _meet(a: tuple[str, ...], b: tuple[str, ...]) -> bool:
    if not a or not b:
        rest = a or b
        return all(chunk == "**" for chunk in rest)
    if a[0] == "**" or b[0] == "**":
        deep, other = (a, b) if a[0] == "**" else (b, a)
        if _meet(deep[1:], other):  # ** stands for no chunk
            return True
        # ** swallows other's first chunk (never a verbatim one) and may go on
        return not other[0].startswith("@") and _meet(deep, other[1:])
    return _chunk_meets(a[0], b[0]) and _meet(a[1:], b[1:])
