"""What the pure autopilot asks the I/O layer to do (so autopilot.py never touches a socket)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Union


@dataclass(frozen=True)
class Send:
    """Send this pymavlink message on the link the request came from."""

    msg: Any


@dataclass(frozen=True)
class SetInterval:
    """SET_MESSAGE_INTERVAL on the origin link: interval_us -1 = off, 0 = default rate."""

    msg_id: int
    interval_us: int


@dataclass(frozen=True)
class QueryInterval:
    """GET_MESSAGE_INTERVAL: answer with MESSAGE_INTERVAL for msg_id on the origin link."""

    msg_id: int


@dataclass(frozen=True)
class Emit:
    """Build one instance of telemetry message msg_id now and send it on the origin link."""

    msg_id: int


Action = Union[Send, SetInterval, QueryInterval, Emit]
