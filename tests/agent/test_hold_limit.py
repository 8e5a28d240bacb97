"""A lockstep companion holding for release waits on its vehicle's clock, not the wall clock."""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator

import pytest
from helpers import SCENARIOS
from test_node_tick import FLEET, ME, SPAWN_M, FakeClock, FakeVehicle

from mass_fleet.agent.node import AgentConfig, AgentError, AgentNode
from mass_fleet.comms.memory import InMemoryBus
from mass_fleet.comms.messages import ClockTick
from mass_fleet.config import load_scenario
from mass_fleet.mavlink.vehicle import LocalPosition


class StarvedVehicle(FakeVehicle):
    """A vehicle stepped by a world short of CPU: each poll brings the next 20 ms step (none when
    ``frozen``) after 5 s of the wall clock; holds are recorded by their stamps."""

    def __init__(self, clock: FakeClock, frozen: bool) -> None:
        super().__init__(clock, LocalPosition(1_000, 0.0, 0.0, -10.0, 0.0, 0.0, 0.0, received_s=clock()))
        self.frozen = frozen
        self.holds: list[int | None] = []

    def poll(self) -> int:
        self.clock.t_s += 5.0
        if not self.frozen:
            self.position = dataclasses.replace(self.position, time_boot_ms=self.position.time_boot_ms + 20)
        return 0

    def send_hold(self, yaw: float | None = None, time_boot_ms: int | None = None) -> None:
        self.holds.append(time_boot_ms)


@pytest.fixture
def bus() -> Iterator[InMemoryBus]:
    hub = InMemoryBus()
    yield hub
    hub.close()


@pytest.mark.parametrize("frozen, why", [(False, "0.4 s of vehicle time"),
                                         (True, "0.1 s (wall clock) without the vehicles' clock moving")])
def test_that_a_lockstep_hold_for_release_is_timed_on_the_vehicles_clock(bus: InMemoryBus, frozen: bool, why: str) -> None:
    # given a lockstep companion at READY with a 0.1 s ready limit, never released, whose vehicle
    # takes 5 wall seconds per 20 ms step (a companion that counted wall time would give up at once)
    scenario = load_scenario(SCENARIOS / "static_mapf.yaml")
    clock = FakeClock(100.0)
    vehicle = StarvedVehicle(clock, frozen)
    config = AgentConfig(agent_id=ME, vehicle_url="udpin://127.0.0.1:9", clock="lockstep", spawn_m=SPAWN_M,
                         ready_timeout_s=0.1)
    node = AgentNode(scenario, config, bus, FLEET, clock=clock, vehicle=vehicle)
    world = bus.world_endpoint(FLEET)
    world.publish_tick(ClockTick(tick=-1, t_s=-1.0, released=False, vehicle_time_s=1.0))
    try:
        # when it holds
        with pytest.raises(AgentError, match="not released within") as err:
            node.hold_until_release()
        # then it held once per vehicle step, each stamped just before the step, and gave up after
        # 0.1 s at the pre-release pace in vehicle time (the first step more than 0.4 s past its
        # first), or after 0.1 wall seconds once its vehicle's clock stood still
        assert why in str(err.value)
        assert vehicle.holds == ([999] if frozen else [1_000 + 20 * k - 1 for k in range(1, 23)])
    finally:
        world.close()
        node.close()
