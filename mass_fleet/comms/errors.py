"""Errors of the neighbour-data transport, all rooted in :class:`mass_fleet.errors.MassFleetError`."""

from __future__ import annotations

from mass_fleet.errors import MassFleetError


class CommsError(MassFleetError):
    """Base of every error raised by ``mass_fleet.comms``."""


class WireError(CommsError, ValueError):
    """Bytes that are not a valid message, or a message that cannot be encoded.

    ``reason`` is a short stable code (``oversized``, ``bad_magic``, ``bad_version``,
    ``unknown_type``, ``wrong_type``, ``wrong_length``, ``non_finite``, ``count_too_large``,
    ``bad_value``, ``bad_text``) that
    receivers use as the key of their drop counters; the message text says what exactly is wrong.
    """

    def __init__(self, reason: str, message: str) -> None:
        super().__init__(message)
        self.reason = reason


class KeyFormatError(CommsError, ValueError):
    """A fleet id or agent id that cannot be part of a key expression."""


class EndpointError(CommsError, ValueError):
    """A Zenoh endpoint configuration that breaks our network rules (e.g. not on loopback)."""


class BusClosedError(CommsError, RuntimeError):
    """An operation on a bus or endpoint that has already been closed."""


class BusConnectError(CommsError, ConnectionError):
    """The transport could not be opened (e.g. no router listening at the connect endpoint)."""


class BusUsageError(CommsError, ValueError):
    """A caller error: e.g. publishing another agent's state, or listing an agent as its own neighbour."""
