"""A realtime world moves its truth on the vehicles' clock when a simulator runs them."""

from __future__ import annotations

import pytest
from helpers import SCENARIOS

from mass_fleet.comms import InMemoryBus, wire
from mass_fleet.comms.keys import FleetKeys
from mass_fleet.config import load_scenario
from mass_fleet.world.conductor import World


class LaggingVehicles:
    """A vehicle simulator's control channel whose clock runs at half the wall clock's speed."""

    def __init__(self, release_us: int) -> None:
        self.release_us = release_us
        self.calls = 0

    def time_us(self) -> int:
        self.calls += 1
        return self.release_us + 10_000 * (self.calls // 2)  # 10 ms per two 20 ms ticks


def test_that_a_realtime_world_publishes_truth_at_the_vehicles_time_not_the_wall_clocks() -> None:
    # given a realtime world over vehicles that fall behind the wall clock (0.2 s of 50 Hz ticks)
    scenario = load_scenario(SCENARIOS / "static.yaml", ["run.duration_s=0.2", "run.control_rate_hz=50"])
    hub = InMemoryBus()
    truths: list[float] = []
    hub.subscribe(FleetKeys("f").truth, lambda _key, payload: truths.append(wire.decode_truth(payload).t_s))
    vehicles = LaggingVehicles(release_us=5_000_000)
    world = World(scenario, hub, "f", "realtime", vehicles)  # type: ignore[arg-type]
    # when it flies its ten ticks
    world.run_realtime(release_vehicle_time_s=5.0)
    # then tick k's truth is stamped with the vehicles' time since release (10 ms per two ticks),
    # not the wall clock's k x 20 ms, and the run ends at the vehicles' 0.05 s
    assert truths[:10] == pytest.approx([0.01 * ((k + 1) // 2) for k in range(10)], abs=1e-9)
    assert world.record.end_vehicle_time_s == pytest.approx(5.05)
    hub.close()
