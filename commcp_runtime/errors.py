"""The project's error types; every bad input surfaces as a CommCPError.

Control flow branches on an error's type, never on its text: a message is for a person and
may be reworded. ``tests/test_layout.py`` fails on a test of an exception's text.
"""

from __future__ import annotations


class CommCPError(Exception):
    """Raised for invalid input, payloads, configuration or peers, with a reason a person can act on."""


class SchemaError(CommCPError):
    """A payload does not match its schema; the message names the field."""


class ConfigError(CommCPError):
    """A configuration file or override is invalid; the message names the key."""


class BusError(CommCPError):
    """A Zenoh operation failed or timed out."""


class BusTimeout(BusError):
    """A query got no reply within its timeout (a server that is slow, stalled or gone)."""


class NoResponder(BusError):
    """A query ended at once with no reply: nothing serves its key now."""


class RemoteError(BusError):
    """The peer serving a key answered with an error; ``kind`` is the peer's error type."""

    def __init__(self, message: str, kind: str = "") -> None:
        super().__init__(message)
        self.kind = kind


class Overloaded(CommCPError):
    """A server's queue is full: ask again later or elsewhere."""
