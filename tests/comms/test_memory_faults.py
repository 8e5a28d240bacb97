"""The fault-injecting wrappers: seeded loss and delay (with reordering) on the in-memory bus."""

from __future__ import annotations

import random
import time

import pytest
from comms_net import WAIT_S

from mass_fleet.comms import AgentState, DelayedBus, InMemoryBus, LossyBus
from mass_fleet.comms.memory import key_matches


def _state(agent_id: int, tick: int) -> AgentState:
    return AgentState(agent_id, tick, tick, 0.01 * tick, (0.0, 0.0), (0.0, 0.0), 1.0, (0.0, 0.0))


def test_that_a_lossy_bus_drops_exactly_what_its_seed_says() -> None:
    # given agent 2 publishing through a 30 % lossy wrapper seeded 7
    hub = InMemoryBus()
    lossy = LossyBus(hub, loss=0.3, rng=random.Random(7))
    listener = hub.agent_endpoint("f", 1, {2})
    talker = lossy.agent_endpoint("f", 2, {1})
    replay = random.Random(7)
    expected_drops = sum(replay.random() < 0.3 for _ in range(200))
    # when it publishes 200 states
    for k in range(200):
        talker.publish_state(_state(2, k))
    # then the same samples are lost on every run, and liveliness is untouched
    assert lossy.dropped == expected_drops
    assert 30 < expected_drops < 90
    assert listener.counters == {"accepted": 200 - expected_drops}
    assert listener.alive_neighbours() == {2}
    hub.close()


def test_that_a_delayed_bus_delivers_late_and_jitter_reorders() -> None:
    # given agent 2 publishing through a wrapper adding 20 ms + U(0, 30 ms), seeded
    hub = InMemoryBus()
    delayed = DelayedBus(hub, delay_s=0.02, rng=random.Random(3), jitter_s=0.03)
    listener = hub.agent_endpoint("f", 1, {2})
    talker = delayed.agent_endpoint("f", 2, {1})
    try:
        # when it publishes ticks 0..19 back to back
        sent_at = time.monotonic()
        for k in range(20):
            talker.publish_state(_state(2, k))
        # then all 20 arrive, at least 20 ms later; some overtook others and were stale
        assert listener.wait(lambda _s: sum(listener.counters.values()) == 20, WAIT_S)
        counts = listener.counters
        assert counts["accepted"] + counts["stale"] == 20
        assert counts["stale"] > 0
        assert listener.snapshot()[2].state.tick == 19
        assert listener.snapshot()[2].received_at_s - sent_at >= 0.02
    finally:
        talker.close()
        delayed.close()
        delayed.close()
        hub.close()


@pytest.mark.parametrize(
    ("expr", "key", "expected"),
    [
        ("mass/f/agent/*/state", "mass/f/agent/12/state", True),
        ("mass/f/agent/*/state", "mass/f/agent/12/status", False),
        ("mass/f/agent/*/state", "mass/f2/agent/1/state", False),
        ("mass/**", "mass/f/world/truth", True),
        ("mass/f/**/truth", "mass/f/world/truth", True),
        ("mass/f", "mass/f/world", False),
    ],
)
def test_that_in_memory_key_matching_follows_zenoh_wildcards(expr: str, key: str, expected: bool) -> None:
    # given / when / then
    assert key_matches(expr, key) is expected
