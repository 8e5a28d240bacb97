"""Lockstep waits: a slow process slows the run; it must never change it."""

from __future__ import annotations

from mass_fleet.agent.node import AgentConfig
from mass_fleet.world.conductor import LOCKSTEP_LOSS_TIMEOUT_S


def test_that_a_tick_waits_for_a_setpoint_longer_than_a_companion_waits_for_a_neighbour() -> None:
    # a companion that waited its whole neighbour timeout still answers the tick before the world
    # gives up on it (a setpoint counted late changes the run); and neither wait is as short as the
    # 2 s a neighbour's state once took under a flood of hostile payloads (test_fleet_fuzz.py)
    neighbour_wait_s = AgentConfig.neighbour_timeout_s
    assert LOCKSTEP_LOSS_TIMEOUT_S >= neighbour_wait_s + 2.0
    assert neighbour_wait_s >= 5.0


def test_that_a_lockstep_companion_outwaits_the_worlds_longest_pause_before_taking_its_vehicle_for_lost() -> None:
    # the world holds the vehicles' clock up to LOCKSTEP_LOSS_TIMEOUT_S for one slow companion, and
    # every other vehicle is silent meanwhile: a companion that gave up sooner would fail a sound run
    from helpers import SCENARIOS

    from mass_fleet.agent.node import LOCKSTEP_VEHICLE_SILENCE_S, AgentNode
    from mass_fleet.comms.memory import InMemoryBus
    from mass_fleet.config import load_scenario

    assert LOCKSTEP_VEHICLE_SILENCE_S >= 2 * LOCKSTEP_LOSS_TIMEOUT_S
    scenario = load_scenario(SCENARIOS / "static.yaml")
    hub = InMemoryBus()
    try:
        for clock, silence_s in (("lockstep", LOCKSTEP_VEHICLE_SILENCE_S), ("realtime", 3.0)):
            node = AgentNode(scenario, AgentConfig(agent_id=2, vehicle_url="udpout://127.0.0.1:9", clock=clock,
                                                   spawn_m=(0.0, 0.0)), hub, "f")
            try:
                assert node.client.heartbeat_timeout_s == silence_s
            finally:
                node.close()
    finally:
        hub.close()
