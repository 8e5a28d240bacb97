"""The raw publish/subscribe primitives a bus needs from its network (bytes in, bytes out).

Only these operations differ between the in-memory hub and Zenoh; everything above them
(decoding, validation, newest-sample-wins, liveliness bookkeeping, waiting) is shared in
:mod:`mass_fleet.comms.endpoints`, so both transports behave identically by construction.

A subscription either calls back on the transport's thread (:meth:`Transport.subscribe`) or
queues its samples for the reader to take on its own thread (:meth:`Transport.subscribe_queued`):
a companion's control loop takes its neighbours' states that way, so no Python runs on Zenoh's
threads for them (issue 16; docs/comms.md).
"""

from __future__ import annotations

import queue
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


class QueuedSubscription(ABC):
    """One key's samples, queued in arrival order until the reader takes them.

    Meant for one reading thread. :meth:`wake` may be called from any thread: it makes one
    :meth:`wait` return None, now or at its next call (a wake is a hint to look again, never data).
    """

    @abstractmethod
    def take(self) -> bytes | None:
        """The oldest queued payload, or None if none is queued; never blocks."""

    @abstractmethod
    def wait(self) -> bytes | None:
        """Block until a payload is queued (returned) or :meth:`wake` is called (None); raises
        :class:`~mass_fleet.comms.errors.BusClosedError` if the transport has closed under it."""

    @abstractmethod
    def wake(self) -> None:
        """Make a waiting (or the next) :meth:`wait` return None."""

    @abstractmethod
    def close(self) -> None:
        """Undeclare; idempotent. The reader must not be in :meth:`wait` (wake it first)."""


_WAKE = object()


class CallbackQueue(QueuedSubscription):
    """A queued subscription made of a callback one and a :class:`queue.SimpleQueue` (unbounded):
    what a transport without queues of its own (the in-memory hub) offers."""

    def __init__(self, transport: Transport, key: str) -> None:
        self._queue: queue.SimpleQueue[object] = queue.SimpleQueue()
        self._handle = transport.subscribe(key, lambda _key, payload: self._queue.put(payload))

    def take(self) -> bytes | None:
        while True:
            try:
                item = self._queue.get_nowait()
            except queue.Empty:
                return None
            if item is not _WAKE:
                return item  # type: ignore[return-value]

    def wait(self) -> bytes | None:
        item = self._queue.get()
        return None if item is _WAKE else item  # type: ignore[return-value]

    def wake(self) -> None:
        self._queue.put(_WAKE)

    def close(self) -> None:
        self._handle.close()


class Transport(ABC):
    """Key-addressed byte transport with liveliness tokens (the subset of Zenoh we use)."""

    @abstractmethod
    def put(self, key: str, payload: bytes) -> None:
        """Publish ``payload`` on ``key`` (a concrete key, no wildcards)."""

    @abstractmethod
    def subscribe(self, key_expr: str, callback: SampleCallback) -> Handle:
        """Deliver every later sample whose key matches ``key_expr`` (``*`` = one chunk)."""

    def subscribe_queued(self, key: str) -> QueuedSubscription:
        """Queue every later sample on the concrete ``key`` for the reader to take (no callback
        on the transport's thread)."""
        return CallbackQueue(self, key)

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
