"""The one error type of the project; every bad input surfaces as a CommCPError."""

from __future__ import annotations


class CommCPError(Exception):
    """Raised for invalid input, payloads, configuration or peers, with a reason a person can act on."""


class SchemaError(CommCPError):
    """A payload does not match its schema; the message names the field."""


class ConfigError(CommCPError):
    """A configuration file or override is invalid; the message names the key."""


class BusError(CommCPError):
    """A Zenoh operation failed or timed out."""
