"""Queued states (``queued_states=True``, what a companion flies with): the states wait in queues
for the reading thread, and a barrier blocked on one queue is woken by what can end it.

The contract suite (test_bus_contract.py) runs queued too; these are what only queues have. In
the wake tests the watchdog is made slower than the test's deadline, so that only the event
itself can end the wait.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterator

import pytest
from comms_net import WAIT_S, Net
from test_bus_contract import state

from mass_fleet.comms import ClockTick, endpoints, wire
from mass_fleet.comms.keys import FleetKeys
from mass_fleet.comms.zenoh_bus import QUEUE_CAPACITY

SLOW_WATCH_S = 60.0


@pytest.fixture(params=["memory", pytest.param("zenoh", marks=pytest.mark.zenoh)])
def queued(request: pytest.FixtureRequest, fleet: str) -> Iterator[Net]:
    endpoint = request.getfixturevalue("router_endpoint") if request.param == "zenoh" else None
    network = Net(request.param, fleet, endpoint, queued=True)
    try:
        yield network
    finally:
        network.close()


class Barrier:
    """``wait_neighbours_at`` on a thread of its own, with what it returned and when."""

    def __init__(self, call: Callable[[], frozenset[int]]) -> None:
        self.missing: frozenset[int] | None = None
        self.ended = threading.Event()
        self.ended_at = 0.0
        self.thread = threading.Thread(target=self._run, args=(call,))
        self.thread.start()

    def _run(self, call: Callable[[], frozenset[int]]) -> None:
        self.missing = call()
        self.ended_at = time.monotonic()
        self.ended.set()

    def blocked_on_a_queue(self, endpoint: endpoints.AgentEndpoint) -> bool:
        deadline = time.monotonic() + WAIT_S
        while time.monotonic() < deadline:
            with endpoint._cond:
                if endpoint._waiting_on is not None:
                    return True
            if self.ended.wait(0.001):
                return False
        return False

    def join(self) -> frozenset[int] | None:
        assert self.ended.wait(WAIT_S), "the barrier never ended"
        self.thread.join(WAIT_S)
        return self.missing


def test_that_a_blocked_barrier_ends_on_the_state_it_waits_for(queued: Net, monkeypatch: pytest.MonkeyPatch) -> None:
    # given agent 1 blocked on neighbour 2's queue at tick 3, the watchdog slower than the test
    monkeypatch.setattr(endpoints, "WATCH_S", SLOW_WATCH_S)
    eps = queued.agents({1: {2}, 2: {1}})
    barrier = Barrier(lambda: eps[1].wait_neighbours_at(3, timeout_s=SLOW_WATCH_S))
    assert barrier.blocked_on_a_queue(eps[1])
    # when agent 2 publishes its tick-3 state
    eps[2].publish_state(state(2, tick=3))
    # then the barrier ends complete, and the state is kept
    assert barrier.join() == frozenset()
    assert eps[1].snapshot()[2].state == state(2, tick=3)


def test_that_a_blocked_barrier_ends_when_the_neighbour_it_waits_for_dies(queued: Net,
                                                                        monkeypatch: pytest.MonkeyPatch) -> None:
    # given agent 1 blocked on neighbour 2's queue
    monkeypatch.setattr(endpoints, "WATCH_S", SLOW_WATCH_S)
    eps = queued.agents({1: {2, 3}, 2: {1}, 3: {1}})
    eps[3].publish_state(state(3, tick=3))
    assert eps[1].wait(lambda s: 3 in s, WAIT_S)
    barrier = Barrier(lambda: eps[1].wait_neighbours_at(3, timeout_s=SLOW_WATCH_S))
    assert barrier.blocked_on_a_queue(eps[1])
    # when agent 2's endpoint closes (its liveliness token goes)
    eps[2].close()
    # then the barrier ends at once, missing agent 2 only
    assert barrier.join() == {2}


def test_that_a_blocked_barrier_ends_when_the_run_is_finished(queued: Net, monkeypatch: pytest.MonkeyPatch) -> None:
    # given agent 1 blocked on neighbour 2's queue, and the world
    monkeypatch.setattr(endpoints, "WATCH_S", SLOW_WATCH_S)
    eps = queued.agents({1: {2}, 2: {1}})
    world = queued.world()
    barrier = Barrier(lambda: eps[1].wait_neighbours_at(3, timeout_s=SLOW_WATCH_S))
    assert barrier.blocked_on_a_queue(eps[1])
    # when the world says the run is over
    world.publish_tick(ClockTick(tick=3, t_s=0.06, released=True, finished=True))
    # then the barrier ends, agent 2 missing
    assert barrier.join() == {2}


def test_that_closing_the_endpoint_ends_a_blocked_barrier(queued: Net, monkeypatch: pytest.MonkeyPatch) -> None:
    # given agent 1 blocked on neighbour 2's queue
    monkeypatch.setattr(endpoints, "WATCH_S", SLOW_WATCH_S)
    eps = queued.agents({1: {2}, 2: {1}})
    barrier = Barrier(lambda: eps[1].wait_neighbours_at(3, timeout_s=SLOW_WATCH_S))
    assert barrier.blocked_on_a_queue(eps[1])
    # when another thread closes agent 1's endpoint
    eps[1].close()
    # then the barrier ends, and the endpoint is closed
    assert barrier.join() == {2}
    assert eps[1].closed


@pytest.mark.zenoh
def test_that_a_blocked_barrier_ends_when_its_session_closes_under_it(fleet: str, router_endpoint: str,
                                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    # given agent 1 blocked on neighbour 2's queue, on a bus of its own
    monkeypatch.setattr(endpoints, "WATCH_S", SLOW_WATCH_S)
    net = Net("zenoh", fleet, router_endpoint, queued=True)
    try:
        eps = net.agents({1: {2}, 2: {1}})
        barrier = Barrier(lambda: eps[1].wait_neighbours_at(3, timeout_s=SLOW_WATCH_S))
        assert barrier.blocked_on_a_queue(eps[1])
        # when that bus closes before the endpoint does
        net._buses[0].close()
        # then the barrier ends, missing agent 2, and reading the endpoint still works
        assert barrier.join() == {2}
        assert eps[1].snapshot() == {}
        assert eps[1].wait_neighbours_at(4, timeout_s=0.01) == {2}
    finally:
        net.close()


def test_that_the_watchdog_ends_a_barrier_at_its_timeout(queued: Net) -> None:
    # given agent 1 whose neighbour 2 never publishes
    eps = queued.agents({1: {2}, 2: {1}})
    # when it waits 0.3 s at tick 3
    start = time.monotonic()
    missing = eps[1].wait_neighbours_at(3, timeout_s=0.3)
    # then it gives up after the timeout, within the watchdog's period of it
    assert missing == {2}
    assert 0.3 <= time.monotonic() - start < 0.3 + endpoints.WATCH_S + 1.0


def test_that_queued_states_are_decoded_on_the_reading_thread_only(queued: Net) -> None:
    # given agent 1, whose every state taken records the thread it runs on
    eps = queued.agents({1: {2, 3}, 2: {1}, 3: {1}})
    threads: set[int] = set()
    take = eps[1]._on_state

    def recording(key_id: int, key: str, payload: bytes) -> None:
        threads.add(threading.get_ident())
        take(key_id, key, payload)

    eps[1]._on_state = recording  # type: ignore[method-assign]
    # when agents 2 and 3 publish ticks 1 to 20 and agent 1 passes each tick's barrier
    for k in range(1, 21):
        eps[2].publish_state(state(2, tick=k))
        eps[3].publish_state(state(3, tick=k))
        assert eps[1].wait_neighbours_at(k, timeout_s=WAIT_S) == frozenset()
    # then every one of the 40 states was decoded on this thread
    assert eps[1].counters == {"accepted": 40}
    assert threads == {threading.get_ident()}


@pytest.mark.zenoh
def test_that_a_flood_on_one_queue_does_not_hold_up_a_barrier_on_another(fleet: str, router_endpoint: str) -> None:
    # (a full queue holds up every key's receiving: the watchdog's wake drains it; with the watchdog
    # slower than the test, this barrier never ends)
    # given agent 1 blocked on neighbour 2's queue
    net = Net("zenoh", fleet, router_endpoint, queued=True)
    try:
        eps = net.agents({1: {2, 3}, 2: {1}, 3: {1}})
        flooder = net.bus()
        barrier = Barrier(lambda: eps[1].wait_neighbours_at(3, timeout_s=30.0))
        assert barrier.blocked_on_a_queue(eps[1])
        # when 4x a queue's capacity of stale states floods neighbour 3's key, then 2 publishes tick 3
        flood = 4 * QUEUE_CAPACITY
        stale = wire.encode_state(state(3, tick=0, seq=0))
        for _ in range(flood):
            flooder.put(FleetKeys(fleet).state(3), stale)
        eps[2].publish_state(state(2, tick=3))
        eps[3].publish_state(state(3, tick=3, seq=1))
        # then the barrier completes, well before its timeout, and every flooded sample was counted
        assert barrier.join() == frozenset()
        assert eps[1].wait(lambda _s: sum(eps[1].counters.values()) == flood + 2, WAIT_S), eps[1].counters
        assert eps[1].counters == {"accepted": 3, "stale": flood - 1}
    finally:
        net.close()

