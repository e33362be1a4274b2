"""The fake's key-expression matcher agrees with Zenoh's own (``zenoh.KeyExpr``, no session)."""

from __future__ import annotations

import itertools

import pytest
import zenoh

from tests.fakes.keyexpr import check, intersects


def spellings(chunks: tuple[str, ...], longest: int) -> list[str]:
    return ["/".join(c) for n in range(1, longest + 1) for c in itertools.product(chunks, repeat=n)]


def zenoh_accepts(key: str) -> bool:
    try:
        zenoh.KeyExpr(key)
    except zenoh.ZError:
        return False
    return True


def test_the_keys_it_refuses_are_those_zenoh_refuses() -> None:
    keys = spellings(("a", "*", "**", "@v", "", "a*", "x#", "q?"), 3)
    refused = []
    for key in keys:
        try:
            check(key)
        except ValueError:
            refused.append(key)
    assert refused == [k for k in keys if not zenoh_accepts(k)]
    assert len(refused) > len(keys) // 2


def test_two_key_expressions_intersect_exactly_when_they_do_for_zenoh() -> None:
    keys = [k for k in spellings(("a", "b", "*", "**", "@v"), 3) if zenoh_accepts(k)]
    ours = {(x, y) for x in keys for y in keys if intersects(x, y)}
    theirs = {(x, y) for x in keys for y in keys if zenoh.KeyExpr(x).intersects(zenoh.KeyExpr(y))}
    assert ours == theirs and 0 < len(ours) < len(keys) ** 2


@pytest.mark.parametrize(
    ("a", "b", "meet"),
    [
        ("t/*", "t/x", True),
        ("t/*", "t/x/y", False),
        ("t/**", "t", True),
        ("t/**/z", "t/x/y/z", True),
        ("commcp/r/robot/*/message/r1", "commcp/r/robot/r0/message/r2", False),
        ("a/*", "a/@v", False),
    ],
)
def test_examples(a: str, b: str, meet: bool) -> None:
    assert intersects(a, b) is meet and intersects(b, a) is meet
