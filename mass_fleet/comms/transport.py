"""The raw publish/subscribe primitives a bus needs from its network (bytes in, bytes out).

Only these five operations differ between the in-memory hub and Zenoh; everything above them
(decoding, validation, newest-sample-wins, liveliness bookkeeping, waiting) is shared in
:mod:`mass_fleet.comms.endpoints`, so both transports behave identically by construction.
"""

from __future__ import annotations

import threading
from abc import ABC, abstractmethod
from collections.abc import Callable
from typing import Protocol, Self

SampleCallback = Callable[[str, bytes], None]
"""Called with ``(key, payload)`` for every sample put on a matching key, from any thread."""

LivelinessCallback = Callable[[str, bool], None]
"""Called with ``(token_key, alive)`` when a matching token appears (True) or disappears (False)."""


class Handle(Protocol):
    """A declared subscription or token; ``close()`` undeclares it and is idempotent."""

    def close(self) -> None: ...


class Transport(ABC):
    """Key-addressed byte transport with liveliness tokens (the subset of Zenoh we use)."""

    @abstractmethod
    def put(self, key: str, payload: bytes) -> None:
        """Publish ``payload`` on ``key`` (a concrete key, no wildcards)."""

    @abstractmethod
    def subscribe(self, key_expr: str, callback: SampleCallback) -> Handle:
        """Deliver every later sample whose key matches ``key_expr`` (``*`` = one chunk)."""

    @abstractmethod
    def declare_token(self, key: str) -> Handle:
        """Declare a liveliness token; it disappears when the handle or the transport closes."""

    @abstractmethod
    def subscribe_liveliness(self, key_expr: str, callback: LivelinessCallback) -> Handle:
        """Report tokens matching ``key_expr``: the ones alive now (history), then every change."""

    @abstractmethod
    def close(self) -> None:
        """Release the network; idempotent, and closing twice never raises."""

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()


class CallbackHandle:
    """A :class:`Handle` that runs ``undeclare`` once, however often it is closed."""

    def __init__(self, undeclare: Callable[[], None]) -> None:
        self._undeclare: Callable[[], None] | None = undeclare
        self._lock = threading.Lock()

    def close(self) -> None:
        with self._lock:
            undeclare, self._undeclare = self._undeclare, None
        if undeclare is not None:
            undeclare()
