"""Lockstep bring-up limits: counted on the vehicles' clock, so a machine short of CPU is slow, not failed."""

from __future__ import annotations

import types

import pytest
from helpers import SCENARIOS

from mass_fleet.comms import InMemoryBus
from mass_fleet.config import load_scenario
from mass_fleet.world import conductor
from mass_fleet.world.conductor import World, WorldError
from mass_fleet.world.vehicle_clock_limit import PRE_RELEASE_SPEEDUP, VehicleClockLimit, wait_limit


def test_that_the_budget_is_vehicle_seconds_from_the_first_reading_however_slow_the_wall_clock() -> None:
    # given 10 s of budget at a pace of one vehicle second per 100 wall seconds, from vehicle time 50 s
    limit = VehicleClockLimit(budget_s=10.0, stall_s=5.0)
    # then 10 s of vehicle time (1 000 wall seconds) pass, and the 11th does not
    assert all(limit.exceeded(100.0 * k, 50.0 + k, moved=True) is None for k in range(11))
    assert limit.exceeded(1100.0, 61.0, moved=True) == "10 s of vehicle time"


def test_that_a_clock_that_stops_moving_ends_the_wait_after_the_stall_time() -> None:
    # given a vehicle heard from at wall time 0, then silent
    limit = VehicleClockLimit(budget_s=1000.0, stall_s=5.0)
    assert limit.exceeded(0.0, None, moved=True) is None
    # then 5 wall seconds of silence are allowed and more are not, its clock still unknown
    assert limit.exceeded(5.0, None, moved=False) is None
    assert limit.exceeded(5.5, None, moved=False) == "5 s (wall clock) without the vehicles' clock moving"
    # and a message before the clock is known counts as a move
    limit = VehicleClockLimit(budget_s=1000.0, stall_s=5.0)
    assert [limit.exceeded(t, None, moved=True) for t in (0.0, 4.0, 8.0, 12.0)] == [None] * 4


def test_that_the_wall_limit_becomes_its_length_at_the_pre_release_pace() -> None:
    limit = VehicleClockLimit.at_pre_release_pace(120.0)
    assert (limit.budget_s, limit.stall_s) == (120.0 * PRE_RELEASE_SPEEDUP, 120.0)
    lockstep = wait_limit("lockstep", 120.0, now_s=10.0)
    assert isinstance(lockstep, VehicleClockLimit) and lockstep.budget_s == 120.0 * PRE_RELEASE_SPEEDUP


def test_that_a_realtime_wait_is_limited_on_the_wall_clock_from_its_start() -> None:
    limit = wait_limit("realtime", 120.0, now_s=10.0)
    assert limit.exceeded(130.0) is None
    assert limit.exceeded(130.5, vehicle_s=5.0, moved=True) == "120 s"


class StarvedVehicles:
    """A vehicle simulator's control channel on a machine short of CPU: each step of ``dt_us`` takes
    ``wall_s_per_step`` on the (fake) wall clock; ``frozen`` keeps its clock from moving."""

    def __init__(self, wall: types.SimpleNamespace, wall_s_per_step: float, frozen: bool = False) -> None:
        self.wall, self.wall_s_per_step, self.frozen = wall, wall_s_per_step, frozen
        self.time_us = 0

    def step(self, dt_us: int, await_sysids: list[int], timeout_s: float, **_: object) -> tuple[int, list[int]]:
        self.wall.t_s += self.wall_s_per_step
        self.time_us += 0 if self.frozen else dt_us
        return self.time_us, []


@pytest.fixture
def fake_wall(monkeypatch: pytest.MonkeyPatch) -> types.SimpleNamespace:
    """The conductor's wall clock, moved only by the vehicles' steps (its pacing sleeps return at once)."""
    wall = types.SimpleNamespace(t_s=1000.0)
    monkeypatch.setattr(conductor, "time", types.SimpleNamespace(monotonic=lambda: wall.t_s, sleep=lambda s: None,
                                                                 time=lambda: wall.t_s))
    return wall


@pytest.mark.parametrize("frozen, why", [(False, "0.4 s of vehicle time"),
                                         (True, "0.1 s (wall clock) without the vehicles' clock moving")])
def test_that_a_lockstep_world_times_the_bring_up_on_the_vehicles_clock(fake_wall: types.SimpleNamespace,
                                                                        frozen: bool, why: str) -> None:
    # given a lockstep world whose agents never come up, a 0.1 s ready limit, and vehicles that take
    # 5 wall seconds per 20 ms step (a world that counted wall time would give up after one step)
    scenario = load_scenario(SCENARIOS / "static.yaml", ["run.control_rate_hz=50"])
    hub = InMemoryBus()
    vehicles = StarvedVehicles(fake_wall, wall_s_per_step=5.0, frozen=frozen)
    world = World(scenario, hub, "f", "lockstep", vehicles)  # type: ignore[arg-type]
    try:
        # when it waits for them
        with pytest.raises(WorldError, match="agents not ready after (.*): ") as err:
            world.wait_until_ready(0.1)
        # then it gave up after 0.1 s at the pre-release pace in vehicle time (the first step that
        # is more than 0.4 s past the first one, the 22nd), or after 0.1 wall seconds once the
        # vehicles' clock stood still
        assert why in str(err.value)
        assert vehicles.time_us == (0 if frozen else 22 * 20_000)
    finally:
        hub.close()
