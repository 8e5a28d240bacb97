"""One contract suite, run against every bus (``net`` is parametrized: memory and zenoh)."""

from __future__ import annotations

import struct
import threading
import time

import pytest
from comms_net import WAIT_S, Net

from mass_fleet.comms import REALTIME_TICK, AgentState, AgentStatus, ClockTick, Disc, Gaussian, WorldTruth
from mass_fleet.comms import wire


def state(agent_id: int, tick: int, seq: int = 0, **kw: object) -> AgentState:
    fields: dict[str, object] = dict(
        agent_id=agent_id,
        seq=seq,
        tick=tick,
        t_s=0.02 * max(tick, 0),
        pos_m=(float(agent_id), float(tick)),
        vel_m_s=(0.5, -0.25),
        psi=0.75,
        consensus_error=(0.01, -0.02),
    )
    fields.update(kw)
    return AgentState(**fields)  # type: ignore[arg-type]


def test_that_the_newest_sample_wins(net: Net) -> None:
    # given agent 1 listening to agent 2
    eps = net.agents({1: {2}, 2: {1}})
    # when agent 2 publishes ticks 1, 2 and 3
    for k in (1, 2, 3):
        eps[2].publish_state(state(2, tick=k, seq=k))
    # then agent 1 keeps tick 3, with all three accepted
    assert eps[1].wait(lambda s: 2 in s and s[2].state.tick == 3, WAIT_S)
    assert eps[1].snapshot()[2].state == state(2, tick=3, seq=3)
    assert eps[1].counters == {"accepted": 3}


def test_that_an_older_sample_arriving_late_never_replaces_a_newer_one(net: Net) -> None:
    # given agent 1 holding agent 2's tick-5 state
    eps = net.agents({1: {2}, 2: {1}})
    eps[2].publish_state(state(2, tick=5, seq=5))
    assert eps[1].wait(lambda s: 2 in s, WAIT_S)
    # when a tick-4 state (higher seq) and an equal (tick 5, seq 5) duplicate arrive after it
    eps[2].publish_state(state(2, tick=4, seq=9))
    eps[2].publish_state(state(2, tick=5, seq=5, psi=0.0))
    # then both are counted as stale and tick 5 stays
    assert eps[1].wait(lambda _s: eps[1].counters.get("stale") == 2, WAIT_S)
    assert eps[1].snapshot()[2].state.tick == 5
    assert eps[1].snapshot()[2].state.psi == 0.75


def test_that_in_realtime_the_sequence_number_orders_samples(net: Net) -> None:
    # given realtime states (tick -1) with seq 10 then seq 9
    eps = net.agents({1: {2}, 2: {1}})
    eps[2].publish_state(state(2, tick=REALTIME_TICK, seq=10))
    eps[2].publish_state(state(2, tick=REALTIME_TICK, seq=9))
    # then seq 10 is kept and seq 9 dropped as stale
    assert eps[1].wait(lambda _s: eps[1].counters.get("stale") == 1, WAIT_S)
    assert eps[1].snapshot()[2].state.seq == 10


def test_that_an_agent_receives_only_its_neighbours(net: Net) -> None:
    # given agent 1 whose only neighbour is 2, while 3 also flies
    eps = net.agents({1: {2}, 2: {1, 3}, 3: {2}})
    watcher = net.supervisor()
    net.settle({1, 2, 3}, watcher)
    # when 3 and then 2 publish
    eps[3].publish_state(state(3, tick=1))
    eps[2].publish_state(state(2, tick=1))
    # then the network carried both, but agent 1 holds only 2's state
    assert watcher.wait(lambda w: w.snapshot().keys() == {2, 3}, WAIT_S)
    assert eps[1].wait(lambda s: 2 in s, WAIT_S)
    assert eps[1].snapshot().keys() == {2}
    assert eps[1].counters == {"accepted": 1}
    assert eps[2].wait(lambda s: s.keys() == {3}, WAIT_S)


def test_that_the_leader_state_is_kept_apart_from_the_neighbours(net: Net) -> None:
    # given agent 3 with neighbour 2 that also follows leader 1 for the shrink scale
    follower = net.agent(3, {2}, leader_id=1)
    leader = net.agent(1, set())
    net.settle({1, 3})
    # when the leader publishes scale 0.4
    leader.publish_state(state(1, tick=2, scale=0.4))
    # then the follower sees it as leader(), not as a neighbour
    assert follower.wait(lambda _s: follower.leader() is not None, WAIT_S)
    received = follower.leader()
    assert received is not None and received.state.scale == 0.4
    assert follower.snapshot() == {}


def test_that_wait_returns_as_soon_as_data_arrives(net: Net) -> None:
    # given agent 1 blocked in wait() with a 10 s timeout on another thread
    eps = net.agents({1: {2}, 2: {1}})
    done = threading.Event()
    result: list[float] = []

    def waiter() -> None:
        ok = eps[1].wait(lambda s: 2 in s, timeout_s=10.0)
        result.append(time.monotonic())
        done.set()
        assert ok

    thread = threading.Thread(target=waiter)
    thread.start()
    # when agent 2 publishes
    published_at = time.monotonic()
    eps[2].publish_state(state(2, tick=1))
    # then the waiter returns True well before its timeout
    assert done.wait(WAIT_S)
    thread.join(WAIT_S)
    assert result[0] - published_at < 1.0
    assert 2 in eps[1].snapshot()


def test_that_wait_times_out_when_nothing_arrives(net: Net) -> None:
    # given agent 1 whose neighbour 2 never publishes
    eps = net.agents({1: {2}, 2: {1}})
    # when it waits 0.2 s for agent 2's state
    start = time.monotonic()
    ok = eps[1].wait(lambda s: 2 in s, timeout_s=0.2)
    elapsed = time.monotonic() - start
    # then wait() returns False after about 0.2 s
    assert ok is False
    assert 0.19 <= elapsed < 1.0


def test_that_liveliness_appears_and_disappears_when_an_endpoint_closes(net: Net) -> None:
    # given agents 1 and 2 that see each other alive
    eps = net.agents({1: {2, 3}, 2: {1}})
    assert eps[1].alive_neighbours() == {2}
    eps[2].publish_state(state(2, tick=1))
    assert eps[1].wait(lambda s: 2 in s, WAIT_S)
    # when agent 2's endpoint closes
    start = time.monotonic()
    eps[2].close()
    # then agent 1 drops it (token and data) within well under a second
    assert eps[1].wait(lambda _s: eps[1].alive_neighbours() == set(), WAIT_S)
    assert time.monotonic() - start < 0.5
    assert eps[1].snapshot() == {}
    # and a new agent 2 appears again
    net.agent(2, {1})
    assert eps[1].wait(lambda _s: eps[1].alive_neighbours() == {2}, WAIT_S)


def test_that_malformed_payloads_are_counted_and_dropped(net: Net) -> None:
    # given agent 1 listening to agent 2
    eps = net.agents({1: {2}, 2: {1}})
    good = wire.encode_state(state(2, tick=1))
    nan_state = bytearray(good)
    struct.pack_into("<d", nan_state, 4 + 14 + 8 * 5, float("nan"))  # psi
    raw = net.bus()
    key = eps[1].keys.state(2)
    # when garbage of every kind is published raw on agent 2's state key, then one good state
    for payload in (
        b"",
        b"XX\x01\x01" + good[4:],
        b"MF\x02\x01" + good[4:],
        wire.encode_tick(ClockTick(1, 0.0, False)),
        good[:-1],
        good + b"\x00",
        bytes(nan_state),
    ):
        raw.put(key, payload)
    raw.put(eps[1].keys.tick, b"\xff" * 21)
    raw.put(eps[1].keys.truth, b"MF\x01\x03")
    raw.put(key, good)
    # then each is counted under its reason, and only the good one is kept
    assert eps[1].wait(lambda s: 2 in s, WAIT_S)
    assert eps[1].wait(lambda _s: sum(eps[1].counters.values()) == 10, WAIT_S)
    assert eps[1].counters == {
        "wrong_length": 4,
        "bad_magic": 2,
        "bad_version": 1,
        "wrong_type": 1,
        "non_finite": 1,
        "accepted": 1,
    }
    assert eps[1].snapshot()[2].state == state(2, tick=1)


def test_that_a_state_claiming_another_agent_id_is_dropped(net: Net) -> None:
    # given agent 1 listening to agent 2
    eps = net.agents({1: {2}, 2: {1}})
    # when agent 3's state is published on agent 2's key
    net.bus().put(eps[1].keys.state(2), wire.encode_state(state(3, tick=1)))
    # then it is counted as an id mismatch and not kept
    assert eps[1].wait(lambda _s: eps[1].counters.get("id_mismatch") == 1, WAIT_S)
    assert eps[1].snapshot() == {}


def test_that_two_fleets_on_one_network_do_not_see_each_other(net: Net) -> None:
    # given fleet A (this test's) and fleet B, each with agents 1 and 2
    eps_a = net.agents({1: {2}, 2: {1}})
    other = Net.__new__(Net)
    other.__dict__.update(net.__dict__, fleet=f"{net.fleet}-b", _endpoints=[], _observer=None, _buses=[])
    try:
        eps_b = other.agents({1: {2}, 2: {1}})
        # when both fleets' agent 2 publish, B first
        eps_b[2].publish_state(state(2, tick=7, psi=0.5))
        eps_a[2].publish_state(state(2, tick=3, psi=0.25))
        # then each fleet's agent 1 holds only its own fleet's sample
        assert eps_a[1].wait(lambda s: 2 in s, WAIT_S)
        assert eps_b[1].wait(lambda s: 2 in s, WAIT_S)
        assert eps_a[1].snapshot()[2].state.tick == 3
        assert eps_b[1].snapshot()[2].state.tick == 7
        assert eps_a[1].counters == {"accepted": 1}
        # and closing fleet B's agent 2 leaves fleet A's liveliness untouched
        eps_b[2].close()
        assert eps_b[1].wait(lambda _s: eps_b[1].alive_neighbours() == set(), WAIT_S)
        assert eps_a[1].alive_neighbours() == {2}
    finally:
        for endpoint in reversed(other._endpoints):
            endpoint.close()
        for bus in reversed(other._buses):
            bus.close()


def test_that_on_update_runs_after_each_accepted_sample(net: Net) -> None:
    # given agent 1 with an on_update hook that counts calls from any thread (queued states call
    # nobody: they wait for the reader, and the hook then runs for the liveliness change only)
    calls: list[int] = []
    lock = threading.Lock()
    enough = threading.Event()

    def hook() -> None:
        with lock:
            calls.append(1)
            if len(calls) >= 4:
                enough.set()

    listener = net.agent(1, {2}, on_update=hook)
    talker = net.agent(2, {1})
    net.settle({1, 2})
    assert listener.wait(lambda _s: listener.alive_neighbours() == {2}, WAIT_S)
    with lock:
        calls.clear()  # liveliness changes also call the hook; count samples from here on
    # when agent 2 publishes 4 states and one stale one
    for k in (1, 2, 3, 4):
        talker.publish_state(state(2, tick=k))
    talker.publish_state(state(2, tick=0))
    # then the hook ran once per accepted sample: 4 times (queued: none, yet all were taken)
    assert listener.wait(lambda _s: listener.counters.get("stale") == 1, WAIT_S)
    if net.queued:
        assert listener.counters == {"accepted": 4, "stale": 1}
        assert calls == []
    else:
        assert enough.wait(WAIT_S)
        assert len(calls) == 4


def test_that_the_lockstep_barrier_waits_only_for_live_neighbours(net: Net) -> None:
    # given agent 1 with neighbours 2 and 3, all alive
    eps = net.agents({1: {2, 3}, 2: {1}, 3: {1}})
    # when only agent 2 has published tick 4
    eps[2].publish_state(state(2, tick=4))
    # then the tick-4 barrier times out missing agent 3
    assert eps[1].wait(lambda s: 2 in s, WAIT_S)
    assert eps[1].wait_neighbours_at(4, timeout_s=0.1) == {3}
    # and once 3 publishes tick 4 it completes with nobody missing
    eps[3].publish_state(state(3, tick=4))
    assert eps[1].wait_neighbours_at(4, timeout_s=WAIT_S) == frozenset()
    # and when 3 dies, the tick-5 barrier no longer waits for it
    eps[3].close()
    eps[2].publish_state(state(2, tick=5))
    start = time.monotonic()
    assert eps[1].wait_neighbours_at(5, timeout_s=WAIT_S) == {3}
    assert time.monotonic() - start < 1.0


def test_that_the_barrier_waits_for_the_leader_and_ends_with_the_run(net: Net) -> None:
    # given agent 3 with neighbour 2, following leader 1 (not a neighbour), and the world
    follower = net.agent(3, {2}, leader_id=1)
    leader, neighbour = net.agent(1, set()), net.agent(2, {3})
    world = net.world()
    net.settle({1, 2, 3})
    assert follower.wait(lambda _s: follower.alive_neighbours() == {2}, WAIT_S)
    # when its neighbour publishes tick 4, the leader not yet
    neighbour.publish_state(state(2, tick=4))
    assert follower.wait(lambda s: 2 in s, WAIT_S)
    # then a barrier with the leader still waits; once the leader's tick 4 is in, it completes
    start = time.monotonic()
    assert follower.wait_neighbours_at(4, timeout_s=0.1, leader=True) == frozenset()
    assert time.monotonic() - start >= 0.09  # it did wait (for the leader) the whole timeout
    leader.publish_state(state(1, tick=4))
    assert follower.wait(lambda _s: follower.leader() is not None, WAIT_S)
    start = time.monotonic()
    assert follower.wait_neighbours_at(4, timeout_s=WAIT_S, leader=True) == frozenset()
    assert time.monotonic() - start < 1.0
    # and a barrier nobody can complete ends as soon as the world says the run is finished
    world.publish_tick(ClockTick(tick=9, t_s=0.18, released=True, finished=True))
    start = time.monotonic()
    assert follower.wait_neighbours_at(5, timeout_s=WAIT_S) == {2}
    assert time.monotonic() - start < 1.0


def test_that_an_agent_without_truth_does_not_subscribe_to_it(net: Net) -> None:
    # given an agent that computes the truth itself (truth=False) beside one that does not
    eps = {1: net.agent(1, {2}, truth=False), 2: net.agent(2, {1})}
    net.settle({1, 2})
    world = net.world()
    # when the world publishes a truth, then a tick
    world.publish_truth(WorldTruth(t_s=0.04, source_m=(1.0, 2.0), gaussians=(Gaussian(1.0, 2.0, 3.0),), obstacles=()))
    world.publish_tick(ClockTick(tick=2, t_s=0.04, released=True))
    # then both get the tick, only agent 2 the truth
    assert eps[2].wait(lambda _s: eps[2].latest_truth() is not None, WAIT_S)
    assert eps[1].wait_tick(2, WAIT_S) is not None
    assert eps[1].latest_truth() is None and eps[1].counters == {"accepted": 1}


def test_that_truth_and_ticks_reach_every_agent(net: Net) -> None:
    # given two agents and the world
    eps = net.agents({1: {2}, 2: {1}})
    world = net.world()
    truth = WorldTruth(t_s=0.04, source_m=(10.0, -3.0), gaussians=(Gaussian(1.0, 2.0, 3.0),), obstacles=(Disc(4.0, 5.0, 0.5),))
    # when it publishes the truth, then ticks 2 and 1 (late)
    world.publish_truth(truth)
    world.publish_tick(ClockTick(tick=2, t_s=0.04, released=True))
    world.publish_tick(ClockTick(tick=1, t_s=0.02, released=True))
    # then each agent has tick 2 and the truth
    for endpoint in eps.values():
        assert endpoint.wait_tick(2, WAIT_S) == ClockTick(tick=2, t_s=0.04, released=True)
        assert endpoint.wait(lambda _s, e=endpoint: e.latest_truth() is not None, WAIT_S)
        assert endpoint.latest_truth() == truth
        assert endpoint.wait(lambda _s, e=endpoint: e.counters.get("stale") == 1, WAIT_S)
    assert eps[1].wait_tick(3, timeout_s=0.05) is None


def test_that_the_supervisor_sees_every_agents_state_and_status(net: Net) -> None:
    # given three agents and a supervisor watching the fleet
    eps = net.agents({1: {2}, 2: {1, 3}, 3: {2}})
    supervisor = net.supervisor()
    net.settle({1, 2, 3}, supervisor)
    # when each publishes a state and a status, and a foreign-id status is put on agent 3's key
    for i, endpoint in eps.items():
        endpoint.publish_state(state(i, tick=i))
        endpoint.publish_status(phase=i, text=f"agent {i} ready")
    net.bus().put(supervisor.keys.status(3), wire.encode_status(AgentStatus(9, 1, "x")))
    # then it holds all three of each and counts the foreign one
    assert supervisor.wait(lambda s: len(s.snapshot()) == 3 and len(s.statuses()) == 3, WAIT_S)
    assert supervisor.wait(lambda s: s.counters.get("id_mismatch") == 1, WAIT_S)
    assert {i: r.state.tick for i, r in supervisor.snapshot().items()} == {1: 1, 2: 2, 3: 3}
    assert supervisor.statuses()[2].text == "agent 2 ready"
    # (its tokens come from the liveliness history its own subscription asked for, which may
    # arrive after the samples above: waited for, not assumed)
    assert supervisor.wait(lambda s: s.alive_agents() == {1, 2, 3}, WAIT_S), supervisor.alive_agents()


def test_that_closing_twice_never_raises(net: Net) -> None:
    # given an agent endpoint and its bus
    bus = net.bus()
    endpoint = bus.agent_endpoint(net.fleet, 1, {2})
    # when both are closed twice (endpoint first), also through the context manager
    with endpoint:
        pass
    endpoint.close()
    bus.close()
    bus.close()
    # then they report closed, and wait() on a closed endpoint returns False at once
    assert endpoint.closed is True
    assert endpoint.wait(lambda _s: True, timeout_s=WAIT_S) is False


def test_that_misusing_an_endpoint_raises_a_usage_error(net: Net) -> None:
    # given agent 1's endpoint
    from mass_fleet.comms import BusUsageError

    endpoint = net.agent(1, {2})
    # when it publishes agent 2's state, or an agent lists itself as a neighbour
    # then both raise BusUsageError naming the agents
    with pytest.raises(BusUsageError, match=r"^agent 1 cannot publish a state of agent 2$"):
        endpoint.publish_state(state(2, tick=1))
    with pytest.raises(BusUsageError, match=r"^agent 3 lists itself as a neighbour$"):
        net.agent(3, {3, 4})
