"""Per-field validators and JSON converters compiled once per record class.

:func:`commcp_runtime.schema.codec.check_value` interprets a field's annotation on every
construction, and it formats a path for every element on the way, so that an error can
name the exact field. Agents build and decode a few dozen records per step, so that
interpretation costs milliseconds. These compiled functions do the same checks with the
annotation already resolved, and build no error text: on any failure they raise
:class:`Invalid`. The codec then runs the interpreted path again, which raises the precise
:class:`~commcp_runtime.errors.SchemaError`. Both paths accept exactly the same values.
"""

from __future__ import annotations

import functools
import math
import re
import types
import typing
from collections.abc import Callable, Mapping
from typing import Any, Union

import numpy as np

Check = Callable[[Any], Any]
JsonCheck = Callable[[Any, Mapping[str, Any], str], Any]


class Invalid(Exception):
    """A compiled check failed; the interpreted path will say why."""


def _fail(_value: Any) -> Any:
    raise Invalid


@functools.lru_cache(maxsize=512)
def origin(tp: Any) -> Any:
    """``typing.get_origin``, cached (the interpreted checks ask it for every field)."""
    return typing.get_origin(tp)


@functools.lru_cache(maxsize=512)
def args(tp: Any) -> tuple[Any, ...]:
    return typing.get_args(tp)


@functools.lru_cache(maxsize=512)
def optional_inner(tp: Any) -> Any | None:
    """``X`` for ``X | None`` (or ``Optional[X]``), else None."""
    if origin(tp) in (Union, types.UnionType):
        rest = [a for a in args(tp) if a is not type(None)]
        if len(rest) == 1 and len(args(tp)) == 2:
            return rest[0]
    return None


def compile_check(
    tp: Any,
    meta: Mapping[str, Any],
    record: type,
    check_json: JsonCheck,
    default_max_items: int,
    default_max_text: int,
    ident: re.Pattern[str],
) -> Check:
    """The compiled form of ``check_value(value, tp, meta, path)`` (same rules, same order)."""

    def sub(inner_tp: Any) -> Check:
        return compile_check(inner_tp, meta, record, check_json, default_max_items, default_max_text, ident)

    inner = optional_inner(tp)
    if inner is not None:
        check_inner = sub(inner)
        return lambda v: None if v is None else check_inner(v)
    kind = origin(tp)
    if kind is tuple:
        return _tuple_check(args(tp), meta, sub, default_max_items)
    if kind is dict or tp is dict:
        return lambda v: check_json(v, meta, "")
    if tp is bool:
        return lambda v: v if isinstance(v, bool) else _fail(v)
    if tp in (int, float):
        return _number_check(tp, meta)
    if tp is str:
        return _text_check(meta, default_max_text, ident)
    if tp is np.ndarray:
        dtype, ndim = np.dtype(meta["dtype"]), meta["ndim"]
        return lambda v: v if isinstance(v, np.ndarray) and v.dtype == dtype and v.ndim == ndim else _fail(v)
    if isinstance(tp, type) and issubclass(tp, record):
        return lambda v: v if isinstance(v, tp) else _fail(v)
    return _fail


def _tuple_check(
    shape: tuple[Any, ...], meta: Mapping[str, Any], sub: Callable[[Any], Check], default_max_items: int
) -> Check:
    hi, lo = meta.get("max_items", default_max_items), meta.get("min_items", 0)
    if len(shape) == 2 and shape[1] is Ellipsis:
        item = sub(shape[0])

        def homogeneous(v: Any) -> Any:
            if not isinstance(v, tuple | list) or len(v) > hi or len(v) < lo:
                raise Invalid
            return tuple([item(x) for x in v])

        return homogeneous
    checks = [sub(a) for a in shape]

    def fixed(v: Any) -> Any:
        if not isinstance(v, tuple | list) or len(v) > hi or len(v) < lo or len(v) != len(checks):
            raise Invalid
        return tuple([c(x) for c, x in zip(checks, v, strict=True)])

    return fixed


def _number_check(tp: type, meta: Mapping[str, Any]) -> Check:
    lo, hi, finite = meta.get("lo"), meta.get("hi"), meta.get("finite", True)
    is_float = tp is float

    def number(v: Any) -> Any:
        if isinstance(v, bool) or not isinstance(v, int | float) or (not is_float and not isinstance(v, int)):
            raise Invalid
        out = float(v) if is_float else int(v)
        if (
            (is_float and finite and not math.isfinite(out))
            or (lo is not None and out < lo)
            or (hi is not None and out > hi)
        ):
            raise Invalid
        return out

    return number


def _text_check(meta: Mapping[str, Any], default_max_text: int, ident: re.Pattern[str]) -> Check:
    max_len, choices, is_ident = meta.get("max_len", default_max_text), meta.get("choices", ()), meta.get("ident")

    def text(v: Any) -> Any:
        if (
            not isinstance(v, str)
            or len(v) > max_len
            or (choices and v not in choices)
            or (is_ident and not ident.match(v))
        ):
            raise Invalid
        return v

    return text


def compile_from_json(tp: Any, record: type) -> Check:
    """The compiled form of the codec's ``_from_json(value, tp, path)``: lists to tuples,
    objects to nested records (whose own errors make the caller fall back)."""
    inner = optional_inner(tp)
    if inner is not None:
        convert_inner = compile_from_json(inner, record)
        return lambda v: None if v is None else convert_inner(v)
    if origin(tp) is tuple:
        shape = args(tp)
        if len(shape) == 2 and shape[1] is Ellipsis:
            item = compile_from_json(shape[0], record)
            return lambda v: tuple([item(x) for x in v]) if isinstance(v, list) else v
        parts = [compile_from_json(a, record) for a in shape]

        def fixed(v: Any) -> Any:
            if not isinstance(v, list):
                return v
            if len(v) == len(parts):
                return tuple([p(x) for p, x in zip(parts, v, strict=True)])
            return tuple(v)

        return fixed
    if isinstance(tp, type) and issubclass(tp, record):

        def nested(v: Any) -> Any:
            if not isinstance(v, dict):
                raise Invalid
            return tp._from_fields(v)  # type: ignore[attr-defined]

        return nested
    return lambda v: v
