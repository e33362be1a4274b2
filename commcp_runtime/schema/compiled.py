"""Per-field validators, for constructed values and for decoded JSON, compiled once per record class.

A field's rules (its annotation and metadata: types, ranges, lengths, choices, ids, array
dtype and dimensions, item counts) are written only here; a free JSON object's check, which
reads the state of the decoding, comes from the codec. Each field's annotation is resolved once
into a function that validates a value and returns it normalised (lists to tuples, ints to
floats for float fields); agents build and decode a few dozen records per step, so the
checks build no text while a value passes. A failing check raises :class:`Invalid` with its
reason, formatted only then; a container check that catches it adds the element's index
(``[2]``), the record the field's name, and the codec turns it into the
:class:`~commcp_runtime.errors.SchemaError` naming the exact field
(``observation.marks[2].seq: must be >= 0, got -1``).
"""

from __future__ import annotations

import functools
import math
import re
import types
import typing
from collections.abc import Callable, Iterable, Mapping
from typing import Any, Union

import numpy as np

Check = Callable[[Any], Any]
JsonCheck = Callable[[Any, Mapping[str, Any]], Any]


class Invalid(Exception):
    """A value broke a rule: ``reason``, at ``path`` below the level that caught it.

    ``path`` is ``""`` (the value itself), ``"[2]"`` or ``"marks[2].seq"``. ``whole``: the
    reason is a record's own message, which names its fields (``"seq: must be >= 0, got -1"``)
    and goes after the path with a dot.
    """

    def __init__(self, reason: str, path: str = "", whole: bool = False) -> None:
        super().__init__(reason)
        self.reason, self.path, self.whole = reason, path, whole

    def within(self, part: str) -> Invalid:
        """This failure seen one level up: ``part`` (a field name or ``[i]``) before its path."""
        self.path = part + self.path if not self.path or self.path[0] == "[" else f"{part}.{self.path}"
        return self

    def message(self, name: str) -> str:
        """The text a person reads; ``name`` (the record's) stands in for an empty path."""
        if self.whole:
            return f"{self.path}.{self.reason}" if self.path else self.reason
        return f"{self.path or name}: {self.reason}"


def _expected(what: str, value: Any) -> Invalid:
    return Invalid(f"expected {what}, got {type(value).__name__}")


@functools.lru_cache(maxsize=512)
def origin(tp: Any) -> Any:
    """``typing.get_origin``, cached."""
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
    decode: bool = False,
) -> Check:
    """The check of a field annotated ``tp`` with metadata ``meta``: returns the value normalised.

    ``decode``: the check of decoded JSON instead of a constructed value, where a nested
    record arrives as a JSON object and is built (and checked) by its class's ``_from_json``.
    """

    def sub(inner_tp: Any) -> Check:
        return compile_check(inner_tp, meta, record, check_json, default_max_items, default_max_text, ident, decode)

    inner = optional_inner(tp)
    if inner is not None:
        check_inner = sub(inner)
        return lambda v: None if v is None else check_inner(v)
    kind = origin(tp)
    if kind is tuple:
        return _tuple_check(args(tp), meta, sub, default_max_items)
    if kind is dict or tp is dict:
        return lambda v: check_json(v, meta)
    if tp in (bool, int, float, str, np.ndarray):
        return _scalar_check(tp, meta, default_max_text, ident)
    if isinstance(tp, type) and issubclass(tp, record):
        return _record_from_json(tp) if decode else _instance_check(tp)

    def unsupported(_v: Any) -> Any:
        raise Invalid(f"unsupported annotation {tp!r}")

    return unsupported


def _scalar_check(tp: type, meta: Mapping[str, Any], default_max_text: int, ident: re.Pattern[str]) -> Check:
    if tp is bool:
        return _instance_check(bool)
    if tp is str:
        return _text_check(meta, default_max_text, ident)
    if tp is np.ndarray:
        return _array_check(meta)
    return _number_check(tp, meta)


def _instance_check(tp: type) -> Check:
    def instance(v: Any) -> Any:
        if not isinstance(v, tp):
            raise _expected(tp.__name__, v)
        return v

    return instance


def _each(item: Check, v: Any) -> tuple[Any, ...]:
    """``v``'s elements, each through ``item``."""
    out: list[Any] = []
    try:
        for x in v:
            out.append(item(x))
    except Invalid as exc:
        raise exc.within(f"[{len(out)}]") from None
    return tuple(out)


def _elements(checks: Iterable[Check], v: Any) -> tuple[Any, ...]:
    """``v``'s elements, each through its own check (``checks``: one per element)."""
    out: list[Any] = []
    try:
        for check, x in zip(checks, v, strict=True):
            out.append(check(x))
    except Invalid as exc:
        raise exc.within(f"[{len(out)}]") from None
    return tuple(out)


def _tuple_check(
    shape: tuple[Any, ...], meta: Mapping[str, Any], sub: Callable[[Any], Check], default_max_items: int
) -> Check:
    hi, lo = meta.get("max_items", default_max_items), meta.get("min_items", 0)
    if len(shape) == 2 and shape[1] is Ellipsis:
        item, fixed = sub(shape[0]), None
    else:
        fixed = [sub(a) for a in shape]

    def sequence(v: Any) -> Any:
        if not isinstance(v, tuple | list):
            raise _expected("a sequence", v)
        n = len(v)
        if n > hi or n < lo:
            raise Invalid(f"must hold {lo}..{hi} items, got {n}")
        if fixed is None:
            return _each(item, v)
        if n != len(fixed):
            raise Invalid(f"expected {len(fixed)} items, got {n}")
        return _elements(fixed, v)

    return sequence


def _number_check(tp: type, meta: Mapping[str, Any]) -> Check:
    lo, hi, finite = meta.get("lo"), meta.get("hi"), meta.get("finite", True)
    is_float = tp is float

    def number(v: Any) -> Any:
        if isinstance(v, bool) or not isinstance(v, int | float) or (not is_float and not isinstance(v, int)):
            raise _expected(tp.__name__, v)
        out = float(v) if is_float else int(v)
        if is_float and finite and not math.isfinite(out):
            raise Invalid(f"must be finite, got {out}")
        if lo is not None and out < lo:
            raise Invalid(f"must be >= {lo}, got {out}")
        if hi is not None and out > hi:
            raise Invalid(f"must be <= {hi}, got {out}")
        return out

    return number


def _text_check(meta: Mapping[str, Any], default_max_text: int, ident: re.Pattern[str]) -> Check:
    max_len, choices, is_ident = meta.get("max_len", default_max_text), meta.get("choices", ()), meta.get("ident")

    def text(v: Any) -> Any:
        if not isinstance(v, str):
            raise _expected("str", v)
        if len(v) > max_len:
            raise Invalid(f"longer than {max_len} characters ({len(v)})")
        if choices and v not in choices:
            raise Invalid(f"must be one of {', '.join(choices)}; got {v!r}")
        if is_ident and not ident.match(v):
            raise Invalid(f"not a valid id (letters, digits, '_', '-', '.'; max 64): {v!r}")
        return v

    return text


def _array_check(meta: Mapping[str, Any]) -> Check:
    dtype, ndim = np.dtype(meta["dtype"]), meta["ndim"]

    def array(v: Any) -> Any:
        if not isinstance(v, np.ndarray):
            raise _expected("numpy array", v)
        if v.dtype != dtype:
            raise Invalid(f"dtype must be {meta['dtype']}, got {v.dtype}")
        if v.ndim != ndim:
            raise Invalid(f"must have {ndim} dimensions, got shape {v.shape}")
        return v

    return array


def _record_from_json(tp: type) -> Check:
    """A nested record from its decoded JSON object (its ``_from_json`` raises :class:`Invalid` below it)."""

    def nested(v: Any) -> Any:
        if not isinstance(v, dict):
            raise Invalid(f"expected an object for {tp.__name__}, got {type(v).__name__}")
        return tp._from_json(v)  # type: ignore[attr-defined]

    return nested
