"""Validated codec for frozen dataclass messages.

A :class:`Message` encodes to one binary payload (its layout: :mod:`commcp_runtime.schema.wire`):
every top-level ``np.ndarray`` field as raw bytes, everything else as JSON. Decoding checks every
field against the dataclass' annotations and field metadata and raises
:class:`~commcp_runtime.errors.SchemaError` naming the field; nothing else escapes.
"""

from __future__ import annotations

import contextvars
import dataclasses
import json
import math
import re
import typing
from collections.abc import Mapping
from typing import Any, ClassVar, TypeVar

import numpy as np

from commcp_runtime.errors import SchemaError
from commcp_runtime.schema.compiled import Check, Invalid, compile_check, compile_from_json
from commcp_runtime.schema.compiled import args as _args
from commcp_runtime.schema.compiled import optional_inner as _optional_inner
from commcp_runtime.schema.compiled import origin as _origin
from commcp_runtime.schema.wire import arrays_of, fields_of, frame, split

DEFAULT_MAX_TEXT = 256
DEFAULT_MAX_ITEMS = 4096
MAX_JSON_DEPTH = 16
ID_PATTERN = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")

T = TypeVar("T", bound="Record")


def num(lo: float | None = None, hi: float | None = None, finite: bool = True) -> Any:
    """A numeric field with an inclusive range."""
    return dataclasses.field(metadata={"lo": lo, "hi": hi, "finite": finite})


def text(max_len: int = DEFAULT_MAX_TEXT, choices: tuple[str, ...] = (), ident: bool = False, **default: str) -> Any:
    """A string field: bounded length, optionally one of ``choices`` or an id (``default=`` optional)."""
    return dataclasses.field(**default, metadata={"max_len": max_len, "choices": choices, "ident": ident})  # type: ignore[call-overload]


def items(max_items: int = DEFAULT_MAX_ITEMS, min_items: int = 0, empty: bool = False, **inner: Any) -> Any:
    """A tuple field with bounded length; ``inner`` metadata applies to each element.

    ``empty=True`` makes ``()`` the default.
    """
    meta = {"max_items": max_items, "min_items": min_items, **inner}
    if empty:
        return dataclasses.field(default=(), metadata=meta)
    return dataclasses.field(metadata=meta)


def array(dtype: str, ndim: int, optional: bool = False) -> Any:
    """An ``np.ndarray`` field of a fixed dtype and number of dimensions."""
    meta = {"dtype": dtype, "ndim": ndim}
    if optional:
        return dataclasses.field(default=None, metadata=meta)
    return dataclasses.field(metadata=meta)


def json_object(max_bytes: int = 256 * 1024) -> Any:
    """A free JSON object (string keys), bounded in encoded size and depth."""
    return dataclasses.field(default_factory=dict, metadata={"max_bytes": max_bytes})


def _fail(path: str, reason: str) -> SchemaError:
    return SchemaError(f"{path}: {reason}")


_HINTS: dict[type, dict[str, Any]] = {}
_FIELDS: dict[type, tuple[dataclasses.Field[Any], ...]] = {}
_CHECKS: dict[type, list[tuple[str, Check]]] = {}
_CONVERTERS: dict[type, tuple[list[tuple[str, Check, bool]], frozenset[str]]] = {}


def _hints(cls: type) -> dict[str, Any]:
    if cls not in _HINTS:
        _HINTS[cls] = typing.get_type_hints(cls)
    return _HINTS[cls]


def _fields(cls: type) -> tuple[dataclasses.Field[Any], ...]:
    if cls not in _FIELDS:
        _FIELDS[cls] = dataclasses.fields(cls)
    return _FIELDS[cls]


def _checks(cls: type) -> list[tuple[str, Check]]:
    """The class's compiled field checks (see :mod:`commcp_runtime.schema.compiled`)."""
    found = _CHECKS.get(cls)
    if found is None:
        hints = _hints(cls)
        found = [
            (
                f.name,
                compile_check(
                    hints[f.name], f.metadata, Record, _check_json, DEFAULT_MAX_ITEMS, DEFAULT_MAX_TEXT, ID_PATTERN
                ),
            )
            for f in _fields(cls)
        ]
        _CHECKS[cls] = found
    return found


def _converters(cls: type) -> tuple[list[tuple[str, Check, bool]], frozenset[str]]:
    """The class's compiled JSON-to-field converters, whether each field is required, the names."""
    found = _CONVERTERS.get(cls)
    if found is None:
        hints = _hints(cls)
        fields = _fields(cls)
        found = (
            [
                (
                    f.name,
                    compile_from_json(hints[f.name], Record),
                    f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING,
                )
                for f in fields
            ],
            frozenset(f.name for f in fields),
        )
        _CONVERTERS[cls] = found
    return found


def _json_depth(value: Any, depth: int = 0) -> int:
    """Nesting depth of containers (a scalar adds none); stops counting past the limit."""
    level = [value] if isinstance(value, dict | list | tuple) else []
    while level and depth <= MAX_JSON_DEPTH:  # one pass per nesting level, no call per container
        depth += 1
        below: list[Any] = []
        for container in level:
            for child in container.values() if isinstance(container, dict) else container:
                if isinstance(child, dict | list | tuple):
                    below.append(child)
        level = below
    return depth


# While a payload is decoded: its header's length when the header held no NaN/Infinity
# constants, so any JSON object inside it is JSON-serialisable and at most that long.
_DECODED_JSON_BYTES: contextvars.ContextVar[int] = contextvars.ContextVar("decoded_json_bytes", default=-1)


def _check_json(value: Any, meta: Mapping[str, Any], path: str) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise _fail(path, f"expected a JSON object, got {type(value).__name__}")
    max_bytes = meta.get("max_bytes", 256 * 1024)
    if not 0 <= _DECODED_JSON_BYTES.get() <= max_bytes:  # else: known valid and small enough
        try:
            encoded = json.dumps(value, allow_nan=False, separators=(",", ":"))
        except (TypeError, ValueError) as exc:
            raise _fail(path, f"not JSON-serialisable ({exc})") from None
        if len(encoded) > max_bytes:
            raise _fail(path, f"JSON object too large ({len(encoded)} bytes)")
    if _json_depth(value) > MAX_JSON_DEPTH:
        raise _fail(path, f"nested deeper than {MAX_JSON_DEPTH}")
    return value


def _check_number(value: Any, tp: type, meta: Mapping[str, Any], path: str) -> Any:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise _fail(path, f"expected {tp.__name__}, got {type(value).__name__}")
    if tp is int and not isinstance(value, int):
        raise _fail(path, f"expected int, got {type(value).__name__}")
    out = float(value) if tp is float else int(value)
    if tp is float and meta.get("finite", True) and not math.isfinite(out):
        raise _fail(path, f"must be finite, got {out}")
    lo, hi = meta.get("lo"), meta.get("hi")
    if lo is not None and out < lo:
        raise _fail(path, f"must be >= {lo}, got {out}")
    if hi is not None and out > hi:
        raise _fail(path, f"must be <= {hi}, got {out}")
    return out


def _check_text(value: Any, meta: Mapping[str, Any], path: str) -> str:
    if not isinstance(value, str):
        raise _fail(path, f"expected str, got {type(value).__name__}")
    max_len = meta.get("max_len", DEFAULT_MAX_TEXT)
    if len(value) > max_len:
        raise _fail(path, f"longer than {max_len} characters ({len(value)})")
    choices = meta.get("choices", ())
    if choices and value not in choices:
        raise _fail(path, f"must be one of {', '.join(choices)}; got {value!r}")
    if meta.get("ident") and not ID_PATTERN.match(value):
        raise _fail(path, f"not a valid id (letters, digits, '_', '-', '.'; max 64): {value!r}")
    return value


def _check_array(value: Any, meta: Mapping[str, Any], path: str) -> np.ndarray:
    if not isinstance(value, np.ndarray):
        raise _fail(path, f"expected numpy array, got {type(value).__name__}")
    if value.dtype != np.dtype(meta["dtype"]):
        raise _fail(path, f"dtype must be {meta['dtype']}, got {value.dtype}")
    if value.ndim != meta["ndim"]:
        raise _fail(path, f"must have {meta['ndim']} dimensions, got shape {value.shape}")
    return value


def _check_tuple(value: Any, tp: Any, meta: Mapping[str, Any], path: str) -> tuple[Any, ...]:
    if not isinstance(value, tuple | list):
        raise _fail(path, f"expected a sequence, got {type(value).__name__}")
    n = len(value)
    if n > meta.get("max_items", DEFAULT_MAX_ITEMS) or n < meta.get("min_items", 0):
        lo, hi = meta.get("min_items", 0), meta.get("max_items", DEFAULT_MAX_ITEMS)
        raise _fail(path, f"must hold {lo}..{hi} items, got {n}")
    args = _args(tp)
    if len(args) == 2 and args[1] is Ellipsis:
        return tuple(check_value(v, args[0], meta, f"{path}[{i}]") for i, v in enumerate(value))
    if len(args) != n:
        raise _fail(path, f"expected {len(args)} items, got {n}")
    return tuple(check_value(v, a, meta, f"{path}[{i}]") for i, (v, a) in enumerate(zip(value, args, strict=True)))


def check_value(value: Any, tp: Any, meta: Mapping[str, Any], path: str) -> Any:
    """Validate ``value`` against annotation ``tp`` and ``meta``; return it normalised."""
    inner = _optional_inner(tp)
    if inner is not None:
        return None if value is None else check_value(value, inner, meta, path)
    origin = _origin(tp)
    if origin is tuple:
        return _check_tuple(value, tp, meta, path)
    if origin is dict or tp is dict:
        return _check_json(value, meta, path)
    if tp is bool:
        if not isinstance(value, bool):
            raise _fail(path, f"expected bool, got {type(value).__name__}")
        return value
    if tp in (int, float):
        return _check_number(value, tp, meta, path)
    if tp is str:
        return _check_text(value, meta, path)
    if tp is np.ndarray:
        return _check_array(value, meta, path)
    if isinstance(tp, type) and issubclass(tp, Record):
        if not isinstance(value, tp):
            raise _fail(path, f"expected {tp.__name__}, got {type(value).__name__}")
        return value
    raise _fail(path, f"unsupported annotation {tp!r}")


def _from_json(value: Any, tp: Any, path: str) -> Any:
    """Turn decoded JSON into the annotated Python shape (lists to tuples, nested records)."""
    inner = _optional_inner(tp)
    if inner is not None:
        return None if value is None else _from_json(value, inner, path)
    origin = _origin(tp)
    if origin is tuple and isinstance(value, list):
        args = _args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_from_json(v, args[0], f"{path}[{i}]") for i, v in enumerate(value))
        if len(args) == len(value):
            return tuple(_from_json(v, a, f"{path}[{i}]") for i, (v, a) in enumerate(zip(value, args, strict=True)))
        return tuple(value)
    if isinstance(tp, type) and issubclass(tp, Record):
        if not isinstance(value, dict):
            raise _fail(path, f"expected an object for {tp.__name__}, got {type(value).__name__}")
        return tp._from_fields(value, path)
    return value


def to_json(value: Any) -> Any:
    """A record (or tuple of records) as plain JSON data; arrays are not supported here."""
    if isinstance(value, Record):
        out = {}
        for f in _fields(type(value)):
            v = getattr(value, f.name)
            out[f.name] = v if v is None or isinstance(v, str | int | float) else to_json(v)
        return out
    if isinstance(value, tuple):
        return [v if v is None or isinstance(v, str | int | float) else to_json(v) for v in value]
    return value


class Record:
    """Base of every schema dataclass: validation on construction, JSON field conversion."""

    def __post_init__(self) -> None:
        try:
            for name, check in _checks(type(self)):
                object.__setattr__(self, name, check(getattr(self, name)))
        except Exception:  # the interpreted checks below raise the precise SchemaError
            hints = _hints(type(self))
            for f in _fields(type(self)):
                value = check_value(getattr(self, f.name), hints[f.name], f.metadata, f.name)
                object.__setattr__(self, f.name, value)
        self.check()

    def check(self) -> None:
        """Cross-field checks; subclasses raise SchemaError naming the fields."""

    @classmethod
    def _from_fields(cls: type[T], data: Mapping[str, Any], path: str = "") -> T:
        try:
            return cls._from_fields_fast(data)
        except Exception:  # the interpreted path below raises the precise SchemaError
            return cls._from_fields_checked(data, path)

    @classmethod
    def _from_fields_fast(cls: type[T], data: Mapping[str, Any]) -> T:
        converters, names = _converters(cls)
        if not names.issuperset(data):
            raise Invalid
        kwargs = {}
        for name, convert, required in converters:
            if name in data:
                kwargs[name] = convert(data[name])
            elif required:
                raise Invalid
        return cls(**kwargs)

    @classmethod
    def _from_fields_checked(cls: type[T], data: Mapping[str, Any], path: str = "") -> T:
        hints = _hints(cls)
        names = {f.name for f in _fields(cls)}
        unknown = sorted(set(data) - names)
        if unknown:
            raise _fail(path or cls.__name__, f"unknown field(s) {', '.join(unknown)}")
        kwargs = {}
        for f in _fields(cls):
            sub = f"{path}.{f.name}" if path else f.name
            if f.name not in data:
                if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                    raise _fail(sub, "missing")
                continue
            kwargs[f.name] = _from_json(data[f.name], hints[f.name], sub)
        try:
            return cls(**kwargs)
        except SchemaError as exc:
            if path:
                raise SchemaError(f"{path}.{exc}") from None
            raise


class Message(Record):
    """A top-level payload with a versioned schema name and a binary encoding."""

    SCHEMA: ClassVar[str] = ""

    def to_bytes(self) -> bytes:
        fields_json: dict[str, Any] = {}
        arrays: list[dict[str, Any]] = []
        blobs: list[bytes] = []
        offset = 0
        for f in _fields(type(self)):
            value = getattr(self, f.name)
            if isinstance(value, np.ndarray):
                blob = np.ascontiguousarray(value).tobytes()
                arrays.append(
                    {
                        "name": f.name,
                        "dtype": value.dtype.str,
                        "shape": list(value.shape),
                        "offset": offset,
                        "nbytes": len(blob),
                    }
                )
                blobs.append(blob)
                offset += len(blob)
            else:
                fields_json[f.name] = to_json(value)
        header = json.dumps(
            {"schema": self.SCHEMA, "fields": fields_json, "arrays": arrays},
            allow_nan=False,
            separators=(",", ":"),
        ).encode()
        return frame(header, blobs)

    @classmethod
    def from_bytes(cls: type[T], payload: bytes | bytearray | memoryview) -> T:
        token = None
        try:
            header, body, json_bytes = split(bytes(payload))
            if header.get("schema") != getattr(cls, "SCHEMA", None):
                raise _fail("schema", f"expected {getattr(cls, 'SCHEMA', '?')}, got {header.get('schema')!r}")
            data = fields_of(header)
            data.update(arrays_of(_array_fields(cls), header, body))
            token = _DECODED_JSON_BYTES.set(json_bytes)
            return cls._from_fields(data)
        except SchemaError:
            raise
        except (ValueError, TypeError, KeyError, OverflowError, RecursionError, MemoryError) as exc:
            raise SchemaError(f"payload: malformed ({type(exc).__name__}: {exc})") from None
        finally:
            if token is not None:
                _DECODED_JSON_BYTES.reset(token)


def _array_fields(cls: type) -> dict[str, Mapping[str, Any]]:
    """The metadata of each ``np.ndarray`` field of ``cls``, by name."""
    return {f.name: f.metadata for f in _fields(cls) if "dtype" in f.metadata}
