"""An in-process bus with Zenoh's semantics, and fault-injecting wrappers for any bus.

:class:`InMemoryBus` is a hub: every endpoint created from the same object shares it, as if all
were connected to one router. Delivery is synchronous in the publisher's thread (outside the
hub's lock), so a test that publishes and then reads needs no waiting at all.

:class:`LossyBus` and :class:`DelayedBus` wrap a bus (in-memory or Zenoh) and perturb only what
*their* endpoints publish, with a seeded RNG so a failing fault test replays exactly. Wrappers do
not own the bus they wrap: closing one stops its own machinery, not the inner bus.
"""

from __future__ import annotations

import heapq
import itertools
import logging
import random
import threading
import time
from collections import Counter
from functools import partial
from typing import Any

from mass_fleet.comms.bus import Bus
from mass_fleet.comms.errors import BusClosedError
from mass_fleet.comms.transport import CallbackHandle, Handle, LivelinessCallback, QueuedSubscription, SampleCallback

_log = logging.getLogger(__name__)


def key_matches(key_expr: str, key: str) -> bool:
    """Zenoh-style matching of a concrete ``key``: ``*`` is one chunk, ``**`` zero or more."""
    return _match(key_expr.split("/"), key.split("/"))


def _match(pattern: list[str], chunks: list[str]) -> bool:
    if not pattern:
        return not chunks
    head, rest = pattern[0], pattern[1:]
    if head == "**":
        return any(_match(rest, chunks[i:]) for i in range(len(chunks) + 1))
    if not chunks:
        return False
    return (head == "*" or head == chunks[0]) and _match(rest, chunks[1:])


class InMemoryBus(Bus):
    """The in-process hub: publish/subscribe and liveliness tokens shared by all its endpoints."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._ids = itertools.count()
        self._subs: dict[int, tuple[str, SampleCallback]] = {}
        self._live_subs: dict[int, tuple[str, LivelinessCallback]] = {}
        self._tokens: Counter[str] = Counter()
        self._closed = False

    def put(self, key: str, payload: bytes) -> None:
        """Deliver ``payload`` to every matching subscriber, in this thread."""
        with self._lock:
            if self._closed:
                raise BusClosedError("in-memory bus is closed")
            targets = [cb for expr, cb in self._subs.values() if key_matches(expr, key)]
        data = bytes(payload)
        for cb in targets:
            _safe_call(cb, key, data)

    def subscribe(self, key_expr: str, callback: SampleCallback) -> Handle:
        with self._lock:
            self._check_open()
            sub_id = next(self._ids)
            self._subs[sub_id] = (key_expr, callback)
        return CallbackHandle(partial(self._drop, self._subs, sub_id))

    def declare_token(self, key: str) -> Handle:
        with self._lock:
            self._check_open()
            self._tokens[key] += 1
            born = self._tokens[key] == 1
            targets = [cb for expr, cb in self._live_subs.values() if key_matches(expr, key)] if born else []
        for cb in targets:
            _safe_call(cb, key, True)
        return CallbackHandle(partial(self._undeclare_token, key))

    def subscribe_liveliness(self, key_expr: str, callback: LivelinessCallback) -> Handle:
        with self._lock:
            self._check_open()
            sub_id = next(self._ids)
            self._live_subs[sub_id] = (key_expr, callback)
            history = [k for k, n in self._tokens.items() if n > 0 and key_matches(key_expr, k)]
        for key in history:
            _safe_call(callback, key, True)
        return CallbackHandle(partial(self._drop, self._live_subs, sub_id))

    def close(self) -> None:
        """Forget every subscription and token (no liveliness callbacks); idempotent."""
        with self._lock:
            self._closed = True
            self._subs.clear()
            self._live_subs.clear()
            self._tokens.clear()

    def _check_open(self) -> None:
        if self._closed:
            raise BusClosedError("in-memory bus is closed")

    def _drop(self, table: dict[int, Any], sub_id: int) -> None:
        with self._lock:
            table.pop(sub_id, None)

    def _undeclare_token(self, key: str) -> None:
        with self._lock:
            if self._tokens[key] <= 0:
                return
            self._tokens[key] -= 1
            died = self._tokens[key] == 0
            if died:
                del self._tokens[key]
            targets = [cb for expr, cb in self._live_subs.values() if key_matches(expr, key)] if died else []
        for cb in targets:
            _safe_call(cb, key, False)


def _safe_call(callback: SampleCallback | LivelinessCallback, key: str, value: bytes | bool) -> None:
    try:
        callback(key, value)  # type: ignore[arg-type]
    except Exception:
        _log.exception("bus callback for %s raised; ignored", key)


class _Wrapper(Bus):
    """Delegates everything to ``inner``; subclasses override :meth:`put`."""

    def __init__(self, inner: Bus) -> None:
        self.inner = inner

    def put(self, key: str, payload: bytes) -> None:
        self.inner.put(key, payload)

    def subscribe(self, key_expr: str, callback: SampleCallback) -> Handle:
        return self.inner.subscribe(key_expr, callback)

    def subscribe_queued(self, key: str) -> QueuedSubscription:
        return self.inner.subscribe_queued(key)

    def declare_token(self, key: str) -> Handle:
        return self.inner.declare_token(key)

    def subscribe_liveliness(self, key_expr: str, callback: LivelinessCallback) -> Handle:
        return self.inner.subscribe_liveliness(key_expr, callback)

    def close(self) -> None:
        """Does not close ``inner`` (the wrapper does not own it)."""


class LossyBus(_Wrapper):
    """Drops each published sample with probability ``loss`` (seeded); liveliness is untouched."""

    def __init__(self, inner: Bus, loss: float, rng: random.Random) -> None:
        if not 0.0 <= loss <= 1.0:
            raise ValueError(f"loss must be in [0, 1], got {loss}")
        super().__init__(inner)
        self.loss = loss
        self._rng = rng
        self._lock = threading.Lock()
        self.dropped = 0
        """How many samples this wrapper has dropped."""

    def put(self, key: str, payload: bytes) -> None:
        with self._lock:
            drop = self._rng.random() < self.loss
            if drop:
                self.dropped += 1
        if not drop:
            self.inner.put(key, payload)


class DelayedBus(_Wrapper):
    """Delivers each published sample ``delay_s`` + U(0, ``jitter_s``) later, from a worker thread.

    With jitter, samples may overtake each other, which is how tests provoke out-of-order arrival.
    Samples still pending at :meth:`close` are discarded.
    """

    def __init__(self, inner: Bus, delay_s: float, rng: random.Random, *, jitter_s: float = 0.0) -> None:
        if delay_s < 0 or jitter_s < 0:
            raise ValueError(f"delay_s and jitter_s must be >= 0, got {delay_s}, {jitter_s}")
        super().__init__(inner)
        self.delay_s = delay_s
        self.jitter_s = jitter_s
        self._rng = rng
        self._cond = threading.Condition()
        self._queue: list[tuple[float, int, str, bytes]] = []
        self._order = itertools.count()
        self._closed = False
        self._worker = threading.Thread(target=self._run, name="DelayedBus", daemon=True)
        self._worker.start()

    def put(self, key: str, payload: bytes) -> None:
        with self._cond:
            if self._closed:
                raise BusClosedError("delayed bus is closed")
            due = time.monotonic() + self.delay_s + self._rng.uniform(0.0, self.jitter_s)
            heapq.heappush(self._queue, (due, next(self._order), key, bytes(payload)))
            self._cond.notify()

    def close(self) -> None:
        """Stop the worker and discard pending samples; idempotent."""
        with self._cond:
            self._closed = True
            self._queue.clear()
            self._cond.notify()
        if self._worker is not threading.current_thread():
            self._worker.join(timeout=5.0)

    def _run(self) -> None:
        while True:
            with self._cond:
                while not self._closed and (not self._queue or self._queue[0][0] > time.monotonic()):
                    timeout = self._queue[0][0] - time.monotonic() if self._queue else None
                    self._cond.wait(timeout)
                if self._closed:
                    return
                _, _, key, payload = heapq.heappop(self._queue)
            try:
                self.inner.put(key, payload)
            except Exception:
                _log.exception("delayed delivery on %s failed; dropped", key)
