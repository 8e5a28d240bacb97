"""Lockstep at a chosen speed (``up --speedup``): the world holds each tick to its deadline, and only
the wall time changes."""

from __future__ import annotations

import types

import pytest
from helpers import SCENARIOS

from mass_fleet.comms import InMemoryBus
from mass_fleet.config import load_scenario
from mass_fleet.world import conductor
from mass_fleet.world.conductor import World
from mass_fleet.world.vehicle_clock_limit import WallPace


def test_that_steps_that_cost_nothing_wait_for_their_deadline_at_the_speedup() -> None:
    # given 20 ms steps at 0.5x real time from wall time 100 s
    pace = WallPace.at_speedup(0.02, 0.5, start_s=100.0)
    now = 100.0
    # when five steps that take no time each wait as told
    for _ in range(5):
        now += pace.wait_s(now)
    # then they took 40 ms of wall time each
    assert now == pytest.approx(100.2)


def test_that_a_slow_step_is_not_made_up_for_with_a_burst() -> None:
    # given 10 ms steps at 1x real time, one of which took a whole second
    pace = WallPace.at_speedup(0.01, 1.0, start_s=0.0)
    assert pace.wait_s(0.0) == pytest.approx(0.01)
    # when the next steps are asked for after it
    waits = [pace.wait_s(1.01), pace.wait_s(1.01), pace.wait_s(1.01)]
    # then one step of lost time is forgiven at most, and the pace goes on from there
    assert waits == pytest.approx([0.0, 0.0, 0.01])


class InstantVehicles:
    """A vehicle simulator's control channel whose steps take no wall time."""

    def __init__(self) -> None:
        self.time_us = 0

    def step(self, dt_us: int, await_sysids: list[int], timeout_s: float, **_: object) -> tuple[int, list[int]]:
        self.time_us += dt_us
        return self.time_us, []


@pytest.fixture
def fake_wall(monkeypatch: pytest.MonkeyPatch) -> types.SimpleNamespace:
    """The conductor's wall clock, moved only by its own waits."""
    wall = types.SimpleNamespace(t_s=1000.0)

    def wait_out(s: float) -> None:
        wall.t_s += s

    monkeypatch.setattr(conductor, "time", types.SimpleNamespace(monotonic=lambda: wall.t_s, sleep=wait_out,
                                                                 time=lambda: wall.t_s))
    return wall


@pytest.mark.parametrize("speedup, wall_s", [(None, 0.0), (0.5, 2.0), (4.0, 0.25)])
def test_that_a_lockstep_flight_takes_its_length_over_the_speedup_and_steps_the_same(
        fake_wall: types.SimpleNamespace, speedup: float | None, wall_s: float) -> None:
    # given a lockstep world flying 1 s at 50 Hz over vehicles that step at once
    scenario = load_scenario(SCENARIOS / "static.yaml", ["run.control_rate_hz=50", "run.duration_s=1"])
    hub = InMemoryBus()
    vehicles = InstantVehicles()
    world = World(scenario, hub, "f", "lockstep", vehicles)  # type: ignore[arg-type]
    try:
        # when it flies the whole run
        start = fake_wall.t_s
        world.run_lockstep(0.0, loss_timeout_s=0.0, speedup=speedup)
        # then its 50 ticks took 1 s over the speedup of wall time (none when unpaced), the vehicles'
        # clock moved the same 1 s, and world.json says at what speed it flew
        assert (world.record.ticks, vehicles.time_us) == (50, 1_000_000)
        assert fake_wall.t_s - start == pytest.approx(wall_s)
        assert world.record.speedup == speedup
    finally:
        hub.close()


@pytest.mark.parametrize("command", [["up"], ["world", "--zenoh", "tcp/127.0.0.1:1"]])
def test_that_a_speedup_for_a_realtime_run_is_refused_before_anything_starts(command: list[str]) -> None:
    from click.testing import CliRunner

    from mass_fleet.cli import main

    done = CliRunner().invoke(main, [*command, str(SCENARIOS / "static.yaml"), "--speedup", "2"])
    assert done.exit_code == 2, done.output
    assert "--speedup is for --clock lockstep" in done.output
