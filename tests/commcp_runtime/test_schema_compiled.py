"""The compiled field checks accept exactly what the interpreted ``check_value`` accepts."""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from commcp_runtime.errors import SchemaError
from commcp_runtime.schema.codec import _checks, _fields, _hints, check_value

from .test_schema import samples

if TYPE_CHECKING:
    from _typeshed import DataclassInstance

CANDIDATES: list[Any] = [
    None,
    True,
    False,
    0,
    -1,
    1,
    7,
    2**40,
    2**70,
    0.5,
    -3.25,
    float("nan"),
    float("inf"),
    "",
    "x",
    "on",
    "bad id!",
    "r0",
    "x" * 300,
    (),
    (1,),
    (1.0, 2.0),
    (1.0, 2.0, 3.0),
    [1.0, 2.0],
    ("A", "B"),
    ("a",) * 70,
    {},
    {"a": 1},
    {"a": float("nan")},
    {"a": [[[[[[[[[[[[[[[[[[1]]]]]]]]]]]]]]]]]]},
    {1: 2},
    np.zeros((2, 2), np.float32),
    np.zeros((2, 2, 3), np.uint8),
    np.zeros((2, 2), np.int32),
    np.zeros(3),
]


def _interpreted(value: Any, tp: Any, meta: Any) -> tuple[bool, Any]:
    try:
        return True, check_value(value, tp, meta, "f")
    except SchemaError:
        return False, None


def _compiled(check: Any, value: Any) -> tuple[bool, Any]:
    try:
        return True, check(value)
    except Exception:
        return False, None


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return a is b
    return type(a) is type(b) and (a == b or (a != a and b != b))


def test_compiled_checks_agree_with_the_interpreted_ones_on_every_field() -> None:
    compared = 0
    for cls, sample in samples().items():
        hints = _hints(cls)
        for field, (name, check) in zip(_fields(cls), _checks(cls), strict=True):
            assert field.name == name
            own = [getattr(sample, name)]
            for value in [*CANDIDATES, *own]:
                ok_i, out_i = _interpreted(value, hints[name], field.metadata)
                ok_c, out_c = _compiled(check, value)
                assert ok_i == ok_c, f"{cls.__name__}.{name} = {value!r}: interpreted {ok_i}, compiled {ok_c}"
                if ok_i:
                    assert _same(out_i, out_c), f"{cls.__name__}.{name}: {out_i!r} vs {out_c!r}"
                compared += 1
    assert compared > 1000


def test_a_bad_value_still_gets_the_precise_message() -> None:
    # every sample is a dataclass instance, though their base ``Message`` is not declared one
    sample = cast("DataclassInstance", samples()[next(iter(samples()))])
    first = _fields(type(sample))[0].name
    try:
        dataclasses.replace(sample, **{first: 12345})
    except SchemaError as exc:
        assert str(exc).startswith(f"{first}:"), exc
    else:  # pragma: no cover - the test data must make this fail
        raise AssertionError("a wrong type was accepted")
