"""The Zenoh adapter: the raw :class:`~mass_fleet.comms.transport.Transport` over a zenoh session.

One :class:`ZenohBus` per process (one session); endpoints from it declare their own subscribers
and tokens. zenoh-python runs our callbacks on its own threads (by default a Python thread per
callback subscriber, fed by Zenoh's network threads), never on an asyncio loop. A queued
subscription (:meth:`ZenohBus.subscribe_queued`) is a FIFO channel instead, which Zenoh's threads
fill without entering Python.

Publishers are declared once per key and cached. Lockstep-critical keys (agent state, clock
tick, world truth) are published ``express`` (no batching delay) with congestion control
``BLOCK`` (reliable on a healthy loopback link: a dropped tick-k state would stall a neighbour
until its loss timeout); status uses ``DROP``, as it is only for display.
"""

from __future__ import annotations

import logging
import threading

import zenoh

from mass_fleet.comms.bus import Bus
from mass_fleet.comms.errors import BusClosedError
from mass_fleet.comms.thread_state import keep_thread_state
from mass_fleet.comms.transport import CallbackHandle, Handle, LivelinessCallback, QueuedSubscription, SampleCallback
from mass_fleet.comms.zenoh_config import ZenohEndpoint, open_session

_log = logging.getLogger(__name__)

QUEUE_CAPACITY = 256
"""Samples a queued subscription holds. A full Zenoh FIFO channel holds up the session's receiving
(every key's) until its reader takes one, so its reader must take them at least once a control
tick: a neighbour sends one a tick, and a flood of hostile payloads has 256 to fill first."""


class ZenohBus(Bus):
    """A :class:`Bus` over one ``zenoh.Session``."""

    def __init__(self, session: zenoh.Session, *, owns_session: bool = True) -> None:
        self.session = session
        self._owns_session = owns_session
        self._lock = threading.Lock()
        self._publishers: dict[str, zenoh.Publisher] = {}
        self._closed = False

    @classmethod
    def open(cls, endpoint: ZenohEndpoint) -> ZenohBus:
        """A bus on a new session for ``endpoint`` (:func:`~mass_fleet.comms.zenoh_config.open_session`);
        raises :class:`~mass_fleet.comms.errors.BusConnectError` if it cannot be opened."""
        return cls(open_session(endpoint))

    def put(self, key: str, payload: bytes) -> None:
        publisher = self._publisher(key)
        try:
            publisher.put(payload)
        except zenoh.ZError as exc:
            if self._closed:
                raise BusClosedError("zenoh bus is closed") from exc
            raise

    def subscribe(self, key_expr: str, callback: SampleCallback) -> Handle:
        def on_sample(sample: zenoh.Sample) -> None:
            keep_thread_state()
            try:
                if sample.kind == zenoh.SampleKind.PUT:
                    callback(str(sample.key_expr), sample.payload.to_bytes())
            except Exception:
                _log.exception("subscriber callback for %s raised; ignored", key_expr)

        with self._lock:
            self._check_open()
            # Called straight from Zenoh's network thread: the default ("indirect") hands every
            # sample to a Python thread of its own per subscriber, which cost the fleet's
            # companions a third of their CPU in thread switches. Our callbacks only decode and
            # store under a lock, so they are safe to run there.
            subscriber = self.session.declare_subscriber(key_expr, zenoh.handlers.Callback(on_sample, indirect=False))
        return CallbackHandle(subscriber.undeclare)

    def subscribe_queued(self, key: str) -> QueuedSubscription:
        with self._lock:
            self._check_open()
            subscriber = self.session.declare_subscriber(key, zenoh.handlers.FifoChannel(QUEUE_CAPACITY))
        return _FifoQueue(self.session, key, subscriber)

    def declare_token(self, key: str) -> Handle:
        with self._lock:
            self._check_open()
            token = self.session.liveliness().declare_token(key)
        return CallbackHandle(token.undeclare)

    def subscribe_liveliness(self, key_expr: str, callback: LivelinessCallback) -> Handle:
        def on_sample(sample: zenoh.Sample) -> None:
            try:
                callback(str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT)
            except Exception:
                _log.exception("liveliness callback for %s raised; ignored", key_expr)

        with self._lock:
            self._check_open()
            subscriber = self.session.liveliness().declare_subscriber(key_expr, on_sample, history=True)
        return CallbackHandle(subscriber.undeclare)

    def close(self) -> None:
        """Undeclare publishers and close the session (if owned); idempotent, never raises."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            publishers, self._publishers = list(self._publishers.values()), {}
        for publisher in publishers:
            try:
                publisher.undeclare()  # type: ignore[no-untyped-call]
            except Exception:
                _log.debug("publisher undeclare failed during close", exc_info=True)
        if self._owns_session:
            try:
                self.session.close()  # type: ignore[no-untyped-call]
            except Exception:
                _log.warning("zenoh session close failed", exc_info=True)

    def _publisher(self, key: str) -> zenoh.Publisher:
        with self._lock:
            self._check_open()
            publisher = self._publishers.get(key)
            if publisher is None:
                critical = not key.endswith("/status")
                publisher = self.session.declare_publisher(
                    key,
                    congestion_control=zenoh.CongestionControl.BLOCK if critical else zenoh.CongestionControl.DROP,
                    express=critical,
                )
                self._publishers[key] = publisher
            return publisher

    def _check_open(self) -> None:
        if self._closed:
            raise BusClosedError("zenoh bus is closed")


class _FifoQueue(QueuedSubscription):
    """A subscriber with a Zenoh FIFO channel: Zenoh's threads push samples without entering Python.

    A wake is a DELETE sample put on the key for this session only (``Locality.SESSION_LOCAL``:
    it never reaches the network); every DELETE reads as a wake, as our keys carry only PUTs.
    """

    def __init__(self, session: zenoh.Session, key: str, subscriber: zenoh.Subscriber[zenoh.Handler[zenoh.Sample]]) -> None:
        self._session = session
        self._key = key
        self._subscriber = subscriber
        self._lock = threading.Lock()
        self._closed = False

    def take(self) -> bytes | None:
        try:
            while (sample := self._subscriber.try_recv()) is not None:
                if sample.kind == zenoh.SampleKind.PUT:
                    return sample.payload.to_bytes()
        except zenoh.ZError:  # the session is closed: nothing more will come
            pass
        return None

    def wait(self) -> bytes | None:
        try:
            sample = self._subscriber.recv()
        except zenoh.ZError as exc:  # the session closed under us: nothing more will come
            raise BusClosedError("zenoh bus is closed") from exc
        return sample.payload.to_bytes() if sample.kind == zenoh.SampleKind.PUT else None

    def wake(self) -> None:
        try:
            self._session.delete(self._key, allowed_destination=zenoh.Locality.SESSION_LOCAL)
        except zenoh.ZError:  # the session is closed, and a waiting recv() has returned already
            pass

    def close(self) -> None:
        with self._lock:
            if self._closed:
                return
            self._closed = True
        try:
            self._subscriber.undeclare()
        except zenoh.ZError:
            _log.debug("queued subscriber undeclare failed during close", exc_info=True)
