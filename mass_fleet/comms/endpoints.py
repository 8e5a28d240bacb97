"""Role-specific endpoints on top of a raw :class:`~mass_fleet.comms.transport.Transport`.

Threading model: transports call back from their own threads (Zenoh's, or the publisher's thread
for the in-memory hub). Each endpoint guards its tables with one ``threading.Condition`` over an
``RLock``; callbacks decode outside the lock, update under it, ``notify_all`` and then call the
optional ``on_update`` hook *outside* the lock. ``on_update`` must be cheap and thread-safe, e.g.
``lambda: loop.call_soon_threadsafe(event.set)``; it must never touch asyncio objects directly.

An agent endpoint with ``queued_states`` takes its neighbours' states differently: each state key
is a :meth:`~mass_fleet.comms.transport.Transport.subscribe_queued` queue, and the thread that
reads (:meth:`AgentEndpoint.snapshot`, :meth:`~AgentEndpoint.drain`) or waits
(:meth:`~AgentEndpoint.wait_neighbours_at`) decodes and keeps them, so no Python runs on the
transport's threads for them. Ticks, truth and liveliness are called back as always, and a change
of those wakes a thread waiting on a queue. What that saves, and why, is in docs/comms.md.

Receivers never raise on bad input: every dropped sample increments ``counters[reason]``, where
reason is a :class:`~mass_fleet.comms.errors.WireError` reason or one of ``id_mismatch``,
``not_neighbour``, ``stale`` (older than, or equal to, the newest kept), ``on_update_error``, and
an agent endpoint's ``implausible_*`` (:mod:`mass_fleet.comms.plausibility`). Accepted samples are
counted under ``accepted``.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Iterable
from functools import partial

from mass_fleet.comms import wire
from mass_fleet.comms.endpoint_base import Clock, OnUpdate, Received, _Endpoint, newer
from mass_fleet.comms.errors import BusClosedError, BusUsageError, WireError
from mass_fleet.comms.keys import validate_agent_id
from mass_fleet.comms.messages import AgentState, AgentStatus, ClockTick, WorldTruth
from mass_fleet.comms.plausibility import JumpFilter, PlausibilityLimits, implausible
from mass_fleet.comms.transport import QueuedSubscription, Transport

_log = logging.getLogger(__name__)

__all__ = ["AgentEndpoint", "Clock", "OnUpdate", "Received", "SupervisorEndpoint", "WorldEndpoint"]

WATCH_S = 0.1
"""How long a thread waits on one neighbour's queue before it looks at all of them again and at
its deadline: the resolution of a queued barrier's timeout, and the longest a full queue of
another key can hold up the transport's receiving while the barrier waits (zenoh_bus.QUEUE_CAPACITY)."""

POLL_S = 0.005
"""A queued endpoint's :meth:`AgentEndpoint.wait` looks at the states this often (states wake nobody)."""


class AgentEndpoint(_Endpoint):
    """Agent ``agent_id``'s view of the bus: publishes its state, keeps its neighbours' newest.

    Subscribes one key per neighbour (never a wildcard), plus ``leader_id``'s state if given (for
    the shrink scale), plus the clock tick and (unless ``truth=False``: a companion computes the
    truth itself, world/truth.py) the world's truth. Declares ``agent/<id>/alive``. With
    ``queued_states`` the states wait in queues for the reading thread (module docstring).
    """

    def __init__(
        self,
        transport: Transport,
        fleet: str,
        agent_id: int,
        neighbours: Iterable[int],
        *,
        leader_id: int | None = None,
        clock: Clock = time.monotonic,
        on_update: OnUpdate | None = None,
        hook_on_states: bool = True,
        truth: bool = True,
        plausibility: PlausibilityLimits | None = None,
        queued_states: bool = False,
    ) -> None:
        super().__init__(transport, fleet, clock, on_update)
        self._limits = plausibility
        """What a neighbour's state must satisfy to be kept (None: any newer state is)."""
        self._jumps = None if plausibility is None else JumpFilter(plausibility)
        self._own_tick = -1
        """The newest tick this agent has waited for (lockstep), for the tick rule."""
        self._hook_on_states = hook_on_states and not queued_states
        """False: ``on_update`` fires for truth, ticks and liveliness only (a companion waits for
        neighbour states on the condition or its queues, so waking its loop for each one is waste).
        Queued states never call it."""
        self.agent_id = validate_agent_id(agent_id)
        self.neighbours = frozenset(validate_agent_id(j) for j in neighbours)
        if self.agent_id in self.neighbours:
            raise BusUsageError(f"agent {agent_id} lists itself as a neighbour")
        self.leader_id = None if leader_id is None else validate_agent_id(leader_id)
        self._sources = self.neighbours | ({self.leader_id} if self.leader_id is not None else set())
        self._sources -= {self.agent_id}
        self._states: dict[int, Received] = {}
        self._alive: set[int] = set()
        self._truth: WorldTruth | None = None
        self._tick: ClockTick | None = None
        self._tick_received_s: float | None = None
        self._barrier: Callable[[], bool] | None = None
        """Set while :meth:`wait_neighbours_at` waits: whether the barrier is complete."""
        self._queues: dict[int, QueuedSubscription] = {}
        """Queued states: each source's queue, in id order."""
        self._waiting_on: QueuedSubscription | None = None
        """The queue a thread is blocked on (under the lock; a change of tick or liveliness wakes it)."""
        self._waiting_since = 0.0
        self._last_in: int | None = None
        """The source whose state a queued barrier waited for last (likely the last to come)."""
        self._watch_stop = threading.Event()
        self._watchdog: threading.Thread | None = None
        try:
            for j in sorted(self._sources):
                if queued_states:
                    queue = transport.subscribe_queued(self.keys.state(j))
                    self._keep(queue)
                    self._queues[j] = queue
                else:
                    self._keep(transport.subscribe(self.keys.state(j), partial(self._on_state, j)))
            for j in sorted(self.neighbours):
                self._keep(transport.subscribe_liveliness(self.keys.alive(j), partial(self._on_alive, j)))
            if truth:
                self._keep(transport.subscribe(self.keys.truth, self._on_truth))
            self._keep(transport.subscribe(self.keys.tick, self._on_tick))
            self._keep(transport.declare_token(self.keys.alive(self.agent_id)))
        except BaseException:
            self.close()
            raise

    # ------------------------------------------------------------ publishing

    def publish_state(self, state: AgentState) -> None:
        """Broadcast this agent's state of the current tick on ``agent/<id>/state``."""
        if state.agent_id != self.agent_id:
            raise BusUsageError(f"agent {self.agent_id} cannot publish a state of agent {state.agent_id}")
        self._check_open()
        self._transport.put(self.keys.state(self.agent_id), wire.encode_state(state))

    def publish_status(self, phase: int, text: str = "") -> None:
        """Publish a low-rate status (phase code and short text) on ``agent/<id>/status``."""
        self._check_open()
        status = AgentStatus(agent_id=self.agent_id, phase=phase, text=text)
        self._transport.put(self.keys.status(self.agent_id), wire.encode_status(status))

    # ------------------------------------------------------------ reading

    def snapshot(self) -> dict[int, Received]:
        """Newest accepted state of each neighbour heard from (a copy; the leader only if a neighbour)."""
        with self._cond:
            self._drain()
            return {j: r for j, r in self._states.items() if j in self.neighbours}

    def leader(self) -> Received | None:
        """Newest state of ``leader_id`` (subscribed even when it is not a neighbour)."""
        with self._cond:
            self._drain()
            return None if self.leader_id is None else self._states.get(self.leader_id)

    def drain(self) -> None:
        """Queued states: decode and keep what has come, now. A reading method does it too; a
        loop calls this whenever it wakes, so that no queue fills (zenoh_bus.QUEUE_CAPACITY).
        Nothing to do otherwise."""
        if self._queues:
            with self._cond:
                self._drain()

    def alive_neighbours(self) -> set[int]:
        """Neighbours whose liveliness token is currently declared."""
        with self._cond:
            return set(self._alive)

    def latest_truth(self) -> WorldTruth | None:
        """Newest world truth (by ``t_s``)."""
        with self._cond:
            return self._truth

    def latest_tick(self) -> ClockTick | None:
        """Newest clock tick (by ``tick``)."""
        with self._cond:
            return self._tick

    def latest_tick_received_s(self) -> float | None:
        """When the newest clock tick arrived, on this endpoint's clock (None: no tick yet)."""
        with self._cond:
            return self._tick_received_s

    # ------------------------------------------------------------ waiting

    def wait(self, predicate: Callable[[dict[int, Received]], bool], timeout_s: float) -> bool:
        """Block until ``predicate(snapshot)`` holds (True) or ``timeout_s`` passes (False).

        The predicate runs under the endpoint's lock each time something changes: keep it quick.
        It may call this endpoint's getters (the lock is re-entrant). Returns False once closed.
        """
        return self._wait(lambda: predicate(self.snapshot()), timeout_s)

    def wait_tick(self, min_tick: int, timeout_s: float) -> ClockTick | None:
        """Block until a clock tick ``>= min_tick`` has arrived; return it, or None on timeout."""
        ok = self._wait(lambda: self._tick is not None and self._tick.tick >= min_tick, timeout_s)
        return self.latest_tick() if ok else None

    def wait_neighbours_at(self, tick: int, timeout_s: float, *, leader: bool = False) -> frozenset[int]:
        """Lockstep barrier: wait until every *live* neighbour's newest state has ``tick >= tick``
        (with ``leader``, the leader's state too), or a clock tick says the run is finished.

        Returns the neighbours still without a tick-``tick`` state (dead ones included); empty
        means all present. A neighbour whose token disappears stops being waited for at once.
        While it waits, a state wakes the waiting thread only if it completes the barrier: the
        others arrive without a thread switch each (issue 16).
        """

        def missing() -> frozenset[int]:
            return frozenset(
                j for j in self.neighbours if (r := self._states.get(j)) is None or r.state.tick < tick
            )

        def awaited() -> frozenset[int]:
            """The sources the barrier still waits for (empty: it is complete)."""
            if self._tick is not None and self._tick.finished:
                return frozenset()
            waiting = missing() & self._alive
            if leader and ((r := self._states.get(self.leader_id)) is None or r.state.tick < tick):  # type: ignore[arg-type]
                return waiting | {self.leader_id}  # type: ignore[arg-type]
            return waiting

        def done() -> bool:
            return not awaited()

        if self._queues:
            with self._cond:
                self._own_tick = max(self._own_tick, tick)
            self._wait_queued(awaited, timeout_s)
            with self._cond:
                return missing()
        with self._cond:
            self._own_tick = max(self._own_tick, tick)
            self._barrier = done
            try:
                self._cond.wait_for(lambda: self._closed or done(), timeout=max(0.0, timeout_s))
            finally:
                self._barrier = None
            return missing()

    def _wait(self, ready: Callable[[], bool], timeout_s: float) -> bool:
        if not self._queues:
            return super()._wait(ready, timeout_s)
        deadline = time.monotonic() + max(0.0, timeout_s)
        with self._cond:
            while not self._closed:
                self._drain()
                if ready():
                    return True
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._waiters += 1
                try:
                    self._cond.wait(min(left, POLL_S))
                finally:
                    self._waiters -= 1
            return False

    # ------------------------------------------------------------ queued states (the reading thread)

    def _drain(self) -> None:
        """Decode and keep every queued state (under the lock; a queue being waited on is its
        waiter's to read)."""
        if self._closed:
            return
        for j, queue in self._queues.items():
            if queue is self._waiting_on:
                continue
            while (payload := queue.take()) is not None:
                self._on_state(j, "", payload)

    def _wait_queued(self, awaited: Callable[[], frozenset[int]], timeout_s: float) -> None:
        """Until ``awaited()`` is empty, the endpoint closes or ``timeout_s`` passes: block on the
        queue of one source awaited. A tick, a liveliness change, close and the watchdog (every
        :data:`WATCH_S`) wake it, to look at every queue and the deadline again.

        Each wake-up is a thread switch, so it waits for the source whose state came last the tick
        before, if that one is awaited: the others' are then most likely in their queues already."""
        deadline = time.monotonic() + max(0.0, timeout_s)
        while True:
            with self._cond:
                self._drain()
                sources = awaited()
                if self._closed or not sources or time.monotonic() >= deadline:
                    return
                j = self._last_in if self._last_in in sources else min(sources)
                queue = self._queues[j]
                self._waiting_on, self._waiting_since = queue, time.monotonic()
                if self._watchdog is None:
                    self._watchdog = threading.Thread(target=self._watch, name=f"agent {self.agent_id} queue watch",
                                                      daemon=True)
                    self._watchdog.start()
            try:
                payload, gone = queue.wait(), False
            except BusClosedError:  # the transport closed under the endpoint: nothing more will come
                payload, gone = None, True
            with self._cond:
                self._waiting_on = None
                self._cond.notify_all()  # close() waits for the queue to be free
                if payload is not None and not self._closed:
                    self._on_state(j, "", payload)
                    self._last_in = j
            if gone:
                return

    def _wake_waiter(self) -> None:
        """Make a thread blocked on a queue look again (from any thread)."""
        with self._cond:
            queue = self._waiting_on
        if queue is not None:
            queue.wake()

    def _watch(self) -> None:
        """The watchdog's thread: wakes a queue waiter that has waited :data:`WATCH_S` (a thread of
        its own, so that nothing on the transport's threads need run for the states)."""
        while not self._watch_stop.wait(WATCH_S):
            with self._cond:
                queue = self._waiting_on
                stuck = queue is not None and time.monotonic() - self._waiting_since >= WATCH_S
            if stuck:
                queue.wake()  # type: ignore[union-attr]

    def _before_undeclare(self) -> None:
        """Closing: stop the watchdog, and wake a thread blocked on a queue and let it leave (a
        queue must not be undeclared under its waiter)."""
        self._watch_stop.set()
        self._wake_waiter()
        with self._cond:
            if not self._cond.wait_for(lambda: self._waiting_on is None, timeout=5.0):
                _log.warning("agent %d: a thread still waits on a state queue; undeclaring anyway", self.agent_id)
        if self._watchdog is not None and self._watchdog is not threading.current_thread():
            self._watchdog.join(timeout=1.0)

    # ------------------------------------------------------------ callbacks (transport threads)

    def _on_state(self, key_id: int, _key: str, payload: bytes) -> None:
        state = self._decode_from(key_id, payload, wire.decode_state)
        if state is None:
            return
        if key_id not in self._sources:
            self._count("not_neighbour")
            return
        with self._cond:
            kept = self._states.get(key_id)
            if self._limits is not None and (reason := implausible(state, self._tick_floor(), self._flight_time_s(),
                                                                   self._limits)):
                self._count(reason)
                return
            if not newer(state, kept):
                self._count("stale")
                return
            if self._jumps is not None and not self._jumps.admit(key_id, state, None if kept is None else kept.state):
                self._count("implausible_jump")
                return
            self._states[key_id] = Received(state, self._clock())
            self._counters["accepted"] += 1
            wake = self._barrier is None or self._waiters > 0 or self._barrier()
        self._changed(hook=self._hook_on_states, wake=wake)

    def _on_alive(self, key_id: int, _key: str, alive: bool) -> None:
        if key_id in self.neighbours:  # the moment a neighbour's liveliness token comes or goes
            _log.info("agent %d: neighbour %d %s", self.agent_id, key_id, "alive" if alive else "gone (liveliness)")
        with self._cond:
            if alive:
                self._alive.add(key_id)
            else:
                self._alive.discard(key_id)
                # A restarted agent starts its seq again at 0: forget the old process's data.
                self._states.pop(key_id, None)
                if self._jumps is not None:
                    self._jumps.forget(key_id)
        self._changed()
        self._wake_waiter()  # a queued barrier stops waiting for a neighbour that is gone

    def _tick_floor(self) -> int:
        """The newest tick this agent knows: its own barrier's, or the world's (under the lock)."""
        world = self._tick.tick if self._tick is not None and self._tick.released else -1
        return max(self._own_tick, world)

    def _flight_time_s(self) -> float | None:
        """The fleet's flight time now by the world's last released tick, run on by our clock since
        it came (under the lock); None before the release."""
        if self._tick is None or not self._tick.released or self._tick_received_s is None:
            return None
        return self._tick.t_s + (self._clock() - self._tick_received_s)

    def _on_truth(self, _key: str, payload: bytes) -> None:
        try:
            truth = wire.decode_truth(payload)
        except WireError as exc:
            self._count(exc.reason)
            return
        with self._cond:
            if self._truth is not None and truth.t_s <= self._truth.t_s:
                self._count("stale")
                return
            self._truth = truth
            self._counters["accepted"] += 1
        self._changed()

    def _on_tick(self, _key: str, payload: bytes) -> None:
        try:
            tick = wire.decode_tick(payload)
        except WireError as exc:
            self._count(exc.reason)
            return
        with self._cond:
            if self._tick is not None and (tick.tick, tick.released) <= (self._tick.tick, self._tick.released):
                self._count("stale")
                return
            self._tick = tick
            self._tick_received_s = self._clock()
            self._counters["accepted"] += 1
        self._changed()
        self._wake_waiter()  # a finished tick ends a queued barrier


class WorldEndpoint(_Endpoint):
    """The world and lockstep conductor: publishes truth and clock ticks (receives nothing)."""

    def __init__(self, transport: Transport, fleet: str) -> None:
        super().__init__(transport, fleet, time.monotonic, None)

    def publish_truth(self, truth: WorldTruth) -> None:
        """Publish the world truth at ``truth.t_s`` on ``world/truth``."""
        self._check_open()
        self._transport.put(self.keys.truth, wire.encode_truth(truth))

    def publish_tick(self, tick: ClockTick) -> None:
        """Publish lockstep tick ``tick.tick`` on ``clock/tick``."""
        self._check_open()
        self._transport.put(self.keys.tick, wire.encode_tick(tick))


class SupervisorEndpoint(_Endpoint):
    """Watches every agent of one fleet (wildcards) for live progress: states, statuses, liveliness.

    ``states_of`` limits the state subscription to those agents (e.g. the leader): every state
    delivered costs a callback and a decode per tick, and a watcher that needs only the leader's
    position should not pay for the whole fleet's at the control rate.
    """

    def __init__(
        self,
        transport: Transport,
        fleet: str,
        *,
        clock: Clock = time.monotonic,
        on_update: OnUpdate | None = None,
        states_of: tuple[int, ...] | None = None,
    ) -> None:
        super().__init__(transport, fleet, clock, on_update)
        self._states: dict[int, Received] = {}
        self._statuses: dict[int, AgentStatus] = {}
        self._alive: set[int] = set()
        try:
            for key in ([self.keys.all_states] if states_of is None else [self.keys.state(i) for i in states_of]):
                self._keep(transport.subscribe(key, self._on_state))
            self._keep(transport.subscribe(self.keys.all_statuses, self._on_status))
            self._keep(transport.subscribe_liveliness(self.keys.all_alive, self._on_alive))
        except BaseException:
            self.close()
            raise

    def snapshot(self) -> dict[int, Received]:
        """Newest state of every agent heard from."""
        with self._cond:
            return dict(self._states)

    def statuses(self) -> dict[int, AgentStatus]:
        """Last status of every agent heard from."""
        with self._cond:
            return dict(self._statuses)

    def alive_agents(self) -> set[int]:
        """Agents whose liveliness token is currently declared."""
        with self._cond:
            return set(self._alive)

    def wait(self, predicate: Callable[[SupervisorEndpoint], bool], timeout_s: float) -> bool:
        """Block until ``predicate(self)`` holds or ``timeout_s`` passes; see AgentEndpoint.wait."""
        return self._wait(lambda: predicate(self), timeout_s)

    def _on_state(self, key: str, payload: bytes) -> None:
        key_id = self.keys.agent_id_of(key, "state")
        state = self._decode_from(key_id, payload, wire.decode_state)
        if state is None:
            return
        with self._cond:
            if not newer(state, self._states.get(key_id)):
                self._count("stale")
                return
            self._states[key_id] = Received(state, self._clock())
            self._counters["accepted"] += 1
        self._changed()

    def _on_status(self, key: str, payload: bytes) -> None:
        key_id = self.keys.agent_id_of(key, "status")
        status = self._decode_from(key_id, payload, wire.decode_status)
        if status is None:
            return
        with self._cond:
            self._statuses[key_id] = status
            self._counters["accepted"] += 1
        self._changed()

    def _on_alive(self, key: str, alive: bool) -> None:
        key_id = self.keys.agent_id_of(key, "alive")
        if key_id is None:
            self._count("id_mismatch")
            return
        with self._cond:
            # A dead agent's last state is kept: the supervisor shows where it stopped.
            (self._alive.add if alive else self._alive.discard)(key_id)
        self._changed()
