"""Validated codec for frozen dataclass messages.

A :class:`Message` encodes to one binary payload (its layout: :mod:`commcp_runtime.schema.wire`):
every top-level ``np.ndarray`` field as raw bytes, everything else as JSON. Construction and
decoding check every field against the dataclass' annotations and field metadata, through the
checks :mod:`commcp_runtime.schema.compiled` makes once per class, and raise
:class:`~commcp_runtime.errors.SchemaError` naming the field (``questions[0].choices[3]: expected
str, got list``); nothing else escapes.
"""

from __future__ import annotations

import contextvars
import dataclasses
import json
import re
import typing
from collections.abc import Mapping
from typing import Any, ClassVar, TypeVar

import numpy as np

from commcp_runtime.errors import SchemaError
from commcp_runtime.schema.compiled import Check, Invalid, compile_check
from commcp_runtime.schema.wire import HEADER, arrays_of, fields_of, frame, split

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


_HINTS: dict[type, dict[str, Any]] = {}
_FIELDS: dict[type, tuple[dataclasses.Field[Any], ...]] = {}
_CHECKS: dict[type, list[tuple[str, Check]]] = {}
_DECODERS: dict[type, tuple[list[tuple[str, Check, Any]], frozenset[str], tuple[str, ...]]] = {}
_REQUIRED = object()  # a decoder's default for a field without one


def _hints(cls: type) -> dict[str, Any]:
    if cls not in _HINTS:
        _HINTS[cls] = typing.get_type_hints(cls)
    return _HINTS[cls]


def _fields(cls: type) -> tuple[dataclasses.Field[Any], ...]:
    if cls not in _FIELDS:
        _FIELDS[cls] = dataclasses.fields(cls)
    return _FIELDS[cls]


def _field_check(cls: type, f: dataclasses.Field[Any], decode: bool = False) -> Check:
    """The compiled check of one field (see :mod:`commcp_runtime.schema.compiled`); ``decode``:
    of its decoded JSON, which builds nested records."""
    return compile_check(
        _hints(cls)[f.name], f.metadata, Record, _check_json, DEFAULT_MAX_ITEMS, DEFAULT_MAX_TEXT, ID_PATTERN, decode
    )


def _checks(cls: type) -> list[tuple[str, Check]]:
    """The class's compiled field checks."""
    found = _CHECKS.get(cls)
    if found is None:
        found = _CHECKS[cls] = [(f.name, _field_check(cls, f)) for f in _fields(cls)]
    return found


def _decoders(cls: type) -> tuple[list[tuple[str, Check, Any]], frozenset[str], tuple[str, ...]]:
    """The class's compiled checks of decoded JSON fields with each field's default (a
    function, or ``_REQUIRED``), the field names, and the names of the required fields."""
    found = _DECODERS.get(cls)
    if found is None:
        decoders = [(f.name, _field_check(cls, f, decode=True), _default_of(f)) for f in _fields(cls)]
        names = frozenset(name for name, _, _ in decoders)
        required = tuple(name for name, _, default in decoders if default is _REQUIRED)
        found = _DECODERS[cls] = (decoders, names, required)
    return found


def _default_of(f: dataclasses.Field[Any]) -> Any:
    if f.default is not dataclasses.MISSING:
        value = f.default
        return lambda: value
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory
    return _REQUIRED


_CONTAINERS = (dict, list, tuple)


def _json_depth(value: Any, depth: int = 0) -> int:
    """Nesting depth of containers (a scalar adds none); stops counting past the limit."""
    level = [value] if isinstance(value, _CONTAINERS) else []
    while level and depth <= MAX_JSON_DEPTH:  # one pass per nesting level, no call per container
        depth += 1
        level = [
            child
            for container in level
            for child in (container.values() if isinstance(container, dict) else container)
            if isinstance(child, _CONTAINERS)
        ]
    return depth


def _brackets(text: str | bytes, start: int = 0, end: int | None = None) -> int:
    """How many containers JSON ``text`` opens (its brackets, those inside strings too): a
    bound on its nesting depth, counted at C speed."""
    if isinstance(text, str):
        return text.count("{", start, end) + text.count("[", start, end)
    return text.count(b"{", start, end) + text.count(b"[", start, end)


class _Header:
    """The header of the payload being decoded, valid JSON without NaN / Infinity constants:
    any JSON object inside it is JSON-serialisable and at most as long; ``shallow``: it opens
    so few containers that none inside it (below the header's own object and its
    ``fields``) can be nested too deep."""

    def __init__(self, payload: bytes, length: int) -> None:
        self.length = length
        self.shallow = _brackets(payload, HEADER.size, HEADER.size + length) - 2 <= MAX_JSON_DEPTH


# While a payload is decoded: its header, when it held no NaN/Infinity constants.
_DECODED_HEADER: contextvars.ContextVar[_Header | None] = contextvars.ContextVar("decoded_header", default=None)


def _check_json(value: Any, meta: Mapping[str, Any]) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise Invalid(f"expected a JSON object, got {type(value).__name__}")
    max_bytes = meta.get("max_bytes", 256 * 1024)
    header = _DECODED_HEADER.get()
    if header is None or header.length > max_bytes:  # else: known valid and small enough
        try:
            encoded = json.dumps(value, allow_nan=False, separators=(",", ":"))
        except (TypeError, ValueError) as exc:
            raise Invalid(f"not JSON-serialisable ({exc})") from None
        if len(encoded) > max_bytes:
            raise Invalid(f"JSON object too large ({len(encoded)} bytes)")
        shallow = _brackets(encoded) <= MAX_JSON_DEPTH
    else:
        shallow = header.shallow
    if not shallow and _json_depth(value) > MAX_JSON_DEPTH:
        raise Invalid(f"nested deeper than {MAX_JSON_DEPTH}")
    return value


_PLAIN = frozenset({str, int, float, bool, type(None)})  # JSON as they are
_NAMES: dict[type, tuple[str, ...]] = {}


def to_json(value: Any) -> Any:
    """A record (or tuple of records) as plain JSON data; arrays are not supported here."""
    if isinstance(value, Record):
        kind = type(value)
        names = _NAMES.get(kind)
        if names is None:
            names = _NAMES[kind] = tuple(f.name for f in _fields(kind))
        out = {}
        for name in names:
            v = getattr(value, name)
            out[name] = v if type(v) in _PLAIN else to_json(v)
        return out
    if isinstance(value, tuple):
        return [v if type(v) in _PLAIN else to_json(v) for v in value]
    return value


class Record:
    """Base of every schema dataclass: validation on construction, JSON field conversion."""

    def __post_init__(self) -> None:
        try:
            for name, check in _checks(type(self)):
                value = getattr(self, name)
                checked = check(value)
                if checked is not value:  # normalised (a list to a tuple, an int to a float)
                    object.__setattr__(self, name, checked)
        except Invalid as exc:
            raise SchemaError(exc.within(name).message(name)) from None
        self.check()

    def check(self) -> None:
        """Cross-field checks; subclasses raise SchemaError naming the fields."""

    @classmethod
    def _from_fields(cls: type[T], data: Mapping[str, Any], path: str = "") -> T:
        """The record from its decoded JSON fields; a SchemaError names the field below ``path``."""
        try:
            return cls._from_json(data)
        except Invalid as exc:
            raise SchemaError((exc.within(path) if path else exc).message(cls.__name__)) from None

    @classmethod
    def _from_json(cls: type[T], data: Mapping[str, Any]) -> T:
        """Like ``_from_fields``, but a failure is an :class:`Invalid` with its path in the record.

        The record is made without ``__init__``: unknown and missing fields are named first,
        then each field goes through its decoding check once (which converts lists to tuples
        and objects to nested records, and validates them as construction would), a field
        left out taking its default (checked too), then the cross-field :meth:`check` runs.
        """
        decoders, names, required = _decoders(cls)
        if not names.issuperset(data):
            raise Invalid(f"unknown field(s) {', '.join(sorted(set(data) - names))}")
        for name in required:
            if name not in data:
                raise Invalid("missing", name)
        record = object.__new__(cls)
        for name, decode, default in decoders:
            value = data[name] if name in data else default()
            try:
                object.__setattr__(record, name, decode(value))
            except Invalid as exc:
                raise exc.within(name) from None
        try:
            record.check()
        except SchemaError as exc:
            raise Invalid(str(exc), whole=True) from None
        return record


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
            whole = bytes(payload)
            header, body, json_bytes = split(whole)
            if header.get("schema") != getattr(cls, "SCHEMA", None):
                raise SchemaError(f"schema: expected {getattr(cls, 'SCHEMA', '?')}, got {header.get('schema')!r}")
            data = fields_of(header)
            data.update(arrays_of(_array_fields(cls), header, body))
            token = _DECODED_HEADER.set(_Header(whole, json_bytes) if json_bytes >= 0 else None)
            return cls._from_fields(data)
        except SchemaError:
            raise
        except (ValueError, TypeError, KeyError, OverflowError, RecursionError, MemoryError) as exc:
            raise SchemaError(f"payload: malformed ({type(exc).__name__}: {exc})") from None
        finally:
            if token is not None:
                _DECODED_HEADER.reset(token)


def _array_fields(cls: type) -> dict[str, Mapping[str, Any]]:
    """The metadata of each ``np.ndarray`` field of ``cls``, by name."""
    return {f.name: f.metadata for f in _fields(cls) if "dtype" in f.metadata}
