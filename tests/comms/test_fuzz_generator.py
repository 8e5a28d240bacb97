"""The hostile payload generator (mass_fleet.comms.fuzz) against real endpoints on the in-memory hub."""

from __future__ import annotations

from collections import Counter

from mass_fleet.comms import AgentState, AgentStatus, ClockTick, InMemoryBus, WorldTruth, Gaussian, Disc
from mass_fleet.comms import wire
from mass_fleet.comms.fuzz import KINDS, HostileGenerator


def _state(agent_id: int, tick: int) -> AgentState:
    return AgentState(agent_id, tick, tick, 0.02 * tick, (float(agent_id), 0.1 * tick), (0.5, -0.25), 0.75, (0.01, -0.02))


def _truth(tick: int) -> WorldTruth:
    return WorldTruth(0.02 * tick, (30.0, 8.0), (Gaussian(20.0, 20.0, 20.0),), (Disc(12.0, -6.0, 3.0),))


def _fed(seed: int, hub: InMemoryBus | None = None) -> HostileGenerator:
    """A generator that has seen ten ticks of agents 2 and 3, the truth and the clock (published on ``hub``)."""
    gen = HostileGenerator(seed, 2, ("state", "truth", "tick", "status"))
    world = hub.world_endpoint("f") if hub is not None else None
    talkers = {j: hub.agent_endpoint("f", j, {1}) for j in (2, 3)} if hub is not None else {}
    for k in range(10):
        for j in (2, 3):
            gen.observe("state", wire.encode_state(_state(j, k)))
            if j in talkers:
                talkers[j].publish_state(_state(j, k))
        gen.observe("truth", wire.encode_truth(_truth(k)))
        gen.observe("tick", wire.encode_tick(ClockTick(k, 0.02 * k, True)))
        if world is not None:
            world.publish_truth(_truth(k))
            world.publish_tick(ClockTick(k, 0.02 * k, True))
    gen.observe("status", wire.encode_status(AgentStatus(2, 3, "RUN")))
    return gen


def test_that_the_generator_is_reproducible_from_its_seed() -> None:
    # given two generators with one seed and one history, and a third with another seed
    a, b, c = _fed(7), _fed(7), _fed(8)
    # when each draws 500 payloads / then the first two agree and the third does not
    draws = [[g.draw() for _ in range(500)] for g in (a, b, c)]
    assert draws[0] == draws[1]
    assert draws[0] != draws[2]


def test_that_every_payload_is_counted_under_its_label_and_none_is_accepted() -> None:
    # given agent 1 (neighbours 2 and 3) and a supervisor holding ten ticks of real traffic
    hub = InMemoryBus()
    agent = hub.agent_endpoint("f", 1, {2, 3})
    supervisor = hub.supervisor_endpoint("f")
    gen = _fed(20240613, hub)
    keys = agent.keys
    key_of = {"state": keys.state(2), "truth": keys.truth, "tick": keys.tick, "status": keys.status(2)}
    before = (agent.snapshot(), agent.latest_truth(), agent.latest_tick(), supervisor.statuses(), supervisor.snapshot())
    agent_counters, supervisor_counters = Counter(agent.counters), Counter(supervisor.counters)
    # when 10 000 hostile payloads are published on their keys
    drawn = [gen.draw() for _ in range(10_000)]
    for h in drawn:
        hub.put(key_of[h.target], h.payload)
    # then agent 1 counted each payload on its keys, and the supervisor each on a state or status
    # key, under the label's reason; neither accepted any, and every class was sent
    expected_agent = Counter(h.reason for h in drawn if h.target != "status")
    expected_supervisor = Counter(h.reason for h in drawn if h.target in ("state", "status"))
    agent_counters.update(expected_agent)
    supervisor_counters.update(expected_supervisor)
    assert Counter(agent.counters) == agent_counters
    assert Counter(supervisor.counters) == supervisor_counters
    assert (agent.snapshot(), agent.latest_truth(), agent.latest_tick(), supervisor.statuses(), supervisor.snapshot()) == before
    assert {h.kind for h in drawn} == set(KINDS)
    assert {"oversized", "wrong_length", "bad_magic", "bad_version", "unknown_type", "wrong_type", "non_finite",
            "count_too_large", "id_mismatch", "stale"} <= expected_agent.keys() | expected_supervisor.keys()
    assert gen.skipped["bit_flip"] > 0  # forgeries (valid and newer after a flip) were drawn again, not sent
    hub.close()


def test_that_a_receiver_a_real_message_behind_takes_no_hostile_payload_for_real() -> None:
    # given agent 1 that has ticks 0 to 8 of agent 2, the truth and the clock, while the generator
    # has seen tick 9 too (its payloads overtake the real tick 9 on the way, as a router's can)
    hub = InMemoryBus()
    agent = hub.agent_endpoint("f", 1, {2})
    talker, world = hub.agent_endpoint("f", 2, {1}), hub.world_endpoint("f")
    gen = HostileGenerator(20240613, 2, ("state", "truth", "tick"))
    for k in range(10):
        gen.observe("state", wire.encode_state(_state(2, k)))
        gen.observe("truth", wire.encode_truth(_truth(k)))
        gen.observe("tick", wire.encode_tick(ClockTick(k, 0.02 * k, True)))
        if k < 9:
            talker.publish_state(_state(2, k))
            world.publish_truth(_truth(k))
            world.publish_tick(ClockTick(k, 0.02 * k, True))
    keys = agent.keys
    key_of = {"state": keys.state(2), "truth": keys.truth, "tick": keys.tick}
    accepted = agent.counters["accepted"]
    # when 10 000 hostile payloads reach it, and then the real tick 9
    drawn = [gen.draw() for _ in range(10_000)]
    for h in drawn:
        hub.put(key_of[h.target], h.payload)
    talker.publish_state(_state(2, 9))
    world.publish_truth(_truth(9))
    world.publish_tick(ClockTick(9, 0.02 * 9, True))
    # then it holds the real tick 9 of each, and accepted one message of each kind, as without the
    # payloads: at most a byte-for-byte replay of a tick-9 message came first, the same message
    assert agent.snapshot()[2].state == _state(2, 9)
    assert (agent.latest_truth(), agent.latest_tick()) == (_truth(9), ClockTick(9, 0.02 * 9, True))
    assert agent.counters["accepted"] == accepted + 3
    assert gen.skipped["bit_flip"] > 0
    hub.close()
