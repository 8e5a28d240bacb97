"""What every endpoint shares: the received-state record, lock and condition, drop counters,
the ``on_update`` hook and an idempotent close. See :mod:`mass_fleet.comms.endpoints` for the
threading model.
"""

from __future__ import annotations

import logging
import threading
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Self

from mass_fleet.comms.errors import BusClosedError, WireError
from mass_fleet.comms.keys import FleetKeys
from mass_fleet.comms.messages import AgentState
from mass_fleet.comms.plausibility import order_key
from mass_fleet.comms.transport import Handle, Transport

_log = logging.getLogger(__name__)

Clock = Callable[[], float]
"""A monotonic clock in seconds (``time.monotonic`` unless a test injects another)."""

OnUpdate = Callable[[], None]
"""Called from any thread after each accepted sample or liveliness change."""


@dataclass(frozen=True, slots=True)
class Received:
    """A neighbour's newest state with the local monotonic time it arrived."""

    state: AgentState
    received_at_s: float
    """Receiver's clock (monotonic) when the sample was accepted; not comparable across hosts. A
    queued state (``queued_states``) is accepted when the reading thread takes it, so its age
    from this is not its age since arrival: what only lockstep companions, which judge a state by
    its tick, use."""

    def age_s(self, now_s: float) -> float:
        """Seconds since arrival on the receiver's clock."""
        return now_s - self.received_at_s


def newer(candidate: AgentState, current: Received | None) -> bool:
    return current is None or order_key(candidate) > order_key(current.state)


class _Endpoint:
    """Shared plumbing: lock + condition, counters, handles, on_update, idempotent close."""

    def __init__(self, transport: Transport, fleet: str, clock: Clock, on_update: OnUpdate | None) -> None:
        self._transport = transport
        self.keys = FleetKeys(fleet)
        self._clock = clock
        self._on_update = on_update
        self._cond = threading.Condition(threading.RLock())
        self._counters: Counter[str] = Counter()
        self._handles: list[Handle] = []
        self._closed = False
        self._waiters = 0
        """Threads in :meth:`_wait` with a predicate of their own (any change may be theirs)."""

    @property
    def counters(self) -> dict[str, int]:
        """A copy of the receive counters (``accepted`` and one key per drop reason)."""
        with self._cond:
            return dict(self._counters)

    @property
    def closed(self) -> bool:
        """True once :meth:`close` has run."""
        return self._closed

    def _count(self, reason: str) -> None:
        """Count a dropped sample and wake waiters (a predicate may watch the counters)."""
        with self._cond:
            self._counters[reason] += 1
            self._cond.notify_all()

    def _decode_from(self, key_id: int | None, payload: bytes, decode: Callable[[bytes], Any]) -> Any | None:
        """Decode a sample published on agent ``key_id``'s key; count and drop garbage and samples
        claiming another agent's id (None then)."""
        try:
            message = decode(payload)
        except WireError as exc:
            self._count(exc.reason)
            return None
        if key_id is None or message.agent_id != key_id:
            self._count("id_mismatch")
            return None
        return message

    def _changed(self, hook: bool = True, wake: bool = True) -> None:
        """Wake waiters (unless ``wake`` is False: none of them can be done yet), then the hook
        (outside the lock, so it may call back into us)."""
        if wake:
            with self._cond:
                self._cond.notify_all()
        if hook and self._on_update is not None:
            try:
                self._on_update()
            except Exception:
                self._count("on_update_error")
                _log.exception("on_update hook raised; ignored")

    def _keep(self, handle: Handle) -> None:
        with self._cond:
            if self._closed:
                handle.close()
                raise BusClosedError("endpoint is closed")
            self._handles.append(handle)

    def _check_open(self) -> None:
        if self._closed:
            raise BusClosedError("endpoint is closed")

    def _wait(self, ready: Callable[[], bool], timeout_s: float) -> bool:
        with self._cond:
            self._waiters += 1
            try:
                self._cond.wait_for(lambda: self._closed or ready(), timeout=max(0.0, timeout_s))
            finally:
                self._waiters -= 1
            return not self._closed and ready()

    def _before_undeclare(self) -> None:
        """Closing, after ``closed`` is set: what a role must do before its handles go."""

    def close(self) -> None:
        """Undeclare every subscription and token; idempotent, never raises."""
        with self._cond:
            if self._closed:
                return
            self._closed = True
            handles, self._handles = self._handles, []
            self._cond.notify_all()
        self._before_undeclare()
        # Undeclare outside the lock: a transport may wait for an in-flight callback that needs it.
        for handle in reversed(handles):
            try:
                handle.close()
            except Exception:
                _log.warning("undeclare failed during close", exc_info=True)

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()
