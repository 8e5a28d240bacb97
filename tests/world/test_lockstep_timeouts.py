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
