"""What only the Zenoh adapter can show: whole sessions going away, and the peer layout."""

from __future__ import annotations

import time

import pytest
from comms_net import WAIT_S

from mass_fleet.comms import AgentState, ZenohBus
from mass_fleet.comms.zenoh_config import ZenohEndpoint, client_endpoint, free_tcp_endpoint

pytestmark = pytest.mark.zenoh


def _state(agent_id: int, tick: int) -> AgentState:
    return AgentState(agent_id, tick, tick, 0.0, (0.0, 0.0), (0.0, 0.0), 1.0, (0.0, 0.0))


def test_that_closing_a_session_drops_its_agents_token_at_once(router_endpoint: str) -> None:
    # given agents 1 and 2 of fleet "zs" on their own client sessions
    with ZenohBus.open(client_endpoint(router_endpoint)) as bus1:
        bus2 = ZenohBus.open(client_endpoint(router_endpoint))
        one = bus1.agent_endpoint("zs", 1, {2})
        bus2.agent_endpoint("zs", 2, {1})
        assert one.wait(lambda _s: one.alive_neighbours() == {2}, WAIT_S)
        # when agent 2's whole session closes (as when its process exits), endpoints left open
        start = time.monotonic()
        bus2.close()
        # then agent 1 sees the token go within well under a second
        assert one.wait(lambda _s: one.alive_neighbours() == set(), WAIT_S)
        assert time.monotonic() - start < 0.5
        one.close()


def test_that_two_peers_connected_directly_exchange_states() -> None:
    # given a listening peer and a peer dialling it, gossip off, on a free loopback port
    endpoint = free_tcp_endpoint()
    with (
        ZenohBus.open(ZenohEndpoint(mode="peer", listen=(endpoint,))) as hub,
        ZenohBus.open(ZenohEndpoint(mode="peer", connect=(endpoint,))) as other,
    ):
        one = hub.agent_endpoint("zp", 1, {2})
        two = other.agent_endpoint("zp", 2, {1})
        assert two.wait(lambda _s: two.alive_neighbours() == {1}, WAIT_S)
        # when agent 2 publishes
        two.publish_state(_state(2, 4))
        # then agent 1 receives it
        assert one.wait(lambda s: 2 in s, WAIT_S)
        assert one.snapshot()[2].state.tick == 4
        one.close()
        two.close()


def test_that_publishing_on_a_closed_bus_raises_a_closed_error(router_endpoint: str) -> None:
    # given a closed bus
    from mass_fleet.comms import BusClosedError

    bus = ZenohBus.open(client_endpoint(router_endpoint))
    bus.close()
    # when / then a put raises our error, not a zenoh one
    with pytest.raises(BusClosedError, match="zenoh bus is closed"):
        bus.put("mass/zc/agent/1/state", b"x")


def test_that_zenoh_threads_keep_their_python_thread_state_between_samples(router_endpoint: str) -> None:
    # given a subscriber whose callback marks a threading.local on the Zenoh thread it runs on (a
    # thread state made for one callback and freed after it takes its thread-locals with it)
    import threading

    marks = threading.local()
    seen: list[tuple[int, bool]] = []
    got = threading.Semaphore(0)

    def on_sample(_key: str, _payload: bytes) -> None:
        seen.append((threading.get_ident(), getattr(marks, "set", False)))
        marks.set = True
        got.release()

    with ZenohBus.open(client_endpoint(router_endpoint)) as sub, ZenohBus.open(client_endpoint(router_endpoint)) as pub:
        handle = sub.subscribe("mass/zk/agent/2/state", on_sample)
        hello = threading.Event()
        probe = sub.subscribe("mass/zk/hello", lambda _k, _p: hello.set())
        while not hello.is_set():  # until the subscriptions have reached the router
            pub.put("mass/zk/hello", b"?")
            hello.wait(0.05)
        # when 30 samples arrive, one at a time
        for n in range(30):
            pub.put("mass/zk/agent/2/state", bytes([n]))
            assert got.acquire(timeout=WAIT_S)
        handle.close()
        probe.close()
    # then on each thread every sample after its first found the thread's earlier mark
    firsts: set[int] = set()
    for ident, marked in seen:
        assert marked == (ident in firsts), seen
        firsts.add(ident)
