"""The real children's command lines, built from a plan (pure)."""

from __future__ import annotations

import sys
from pathlib import Path

from mass_fleet.config.loader import load_scenario
import pytest

from mass_fleet.launch.plan import FleetCommands, FleetPlan, parse_gcs_url, spawn_positions

HERE = Path(__file__).resolve().parent


def _plan(clock: str = "lockstep", overrides: tuple[str, ...] = (), **kw) -> FleetPlan:  # type: ignore[no-untyped-def]
    scenario = load_scenario(HERE / "two_agents.yaml", overrides)
    return FleetPlan(fleet="f123", zenoh_endpoint="tcp/127.0.0.1:7999", clock=clock,  # type: ignore[arg-type]
                     scenario_path=Path("/s/two.yaml"), overrides=("run.seed=4", "fleet.altitude_m=12"),
                     agent_count=2, spawns_m=spawn_positions(scenario), api_base_port=21000, out_dir=Path("/o"), **kw)


def test_that_sim_vehicles_gets_one_start_per_agent_and_the_external_clock_in_lockstep() -> None:
    argv = FleetCommands().sim_vehicles(_plan())
    assert argv[:3] == [sys.executable, "-m", "sim_vehicles"]
    assert argv[3:] == ["--count", "2", "--autopilot", "px4", "--response", "ideal", "--api-port", "21000", "--api-bind-port", "0", "--gcs-port", "0",
                        "--sysid-base", "1", "--start=1,-2", "--start=-4,0.5", "--clock", "external",
                        "--control-port", "0", "--tlog", "/o/tlogs", "--truth-log", "/o/truth.csv"]
    assert FleetCommands().sim_vehicles(_plan("realtime"))[argv.index("--clock") + 1] == "realtime"


def test_that_world_and_agents_get_fleet_endpoint_clock_and_overrides() -> None:
    plan = _plan()
    assert FleetCommands().world(plan, "127.0.0.1:4000") == [
        sys.executable, "-m", "mass_fleet.cli", "world", "/s/two.yaml", "--fleet", "f123",
        "--zenoh", "tcp/127.0.0.1:7999", "--clock", "lockstep", "--vehicles-control", "127.0.0.1:4000",
        "--out", "/o", "--set", "run.seed=4", "--set", "fleet.altitude_m=12"]
    assert FleetCommands().agent(plan, 2) == [
        sys.executable, "-m", "mass_fleet.cli", "agent", "/s/two.yaml", "--id", "2", "--fleet", "f123",
        "--zenoh", "tcp/127.0.0.1:7999", "--vehicle", "udpin://127.0.0.1:21001", "--clock", "lockstep",
        "--spawn=-4,0.5", "--ticks-log", "/o/logs/agent-2.ticks.csv", "--stub-vehicle", "--set", "run.seed=4", "--set", "fleet.altitude_m=12"]


def test_that_a_zenoh_config_file_reaches_the_world_and_every_companion_only_when_given() -> None:
    # given a plan with the user's zenoh config file / when the children's command lines are built
    plan = _plan(zenoh_config=Path("/etc/fleet/zenoh.json5"))
    world, agent = FleetCommands().world(plan, None), FleetCommands().agent(plan, 2)
    # then both pass it on, and neither does without one
    for argv in (world, agent):
        assert argv[argv.index("--zenoh-config") + 1] == "/etc/fleet/zenoh.json5"
    assert "--zenoh-config" not in FleetCommands().world(_plan(), None) + FleetCommands().agent(_plan(), 1)


def test_that_only_companions_of_the_stubs_are_told_their_vehicle_is_an_ideal_double_integrator() -> None:
    assert "--stub-vehicle" in FleetCommands().agent(_plan(), 1)
    identified = _plan(stub_response="identified")
    assert "--stub-vehicle" not in FleetCommands().agent(identified, 1)
    argv = FleetCommands().sim_vehicles(identified)
    assert argv[argv.index("--response") + 1] == "identified"
    for source in ("external", "px4-sitl", "ardupilot-sitl"):
        plan = _plan("realtime", vehicles=source, external_urls=("udpout://127.0.0.1:14600", "tcp://127.0.0.1:5770"))
        assert "--stub-vehicle" not in FleetCommands().agent(plan, 1)


def test_that_external_vehicles_are_flown_at_their_urls_with_a_companion_tlog() -> None:
    # given a plan for external vehicles that booted elsewhere than the release points
    plan = _plan("realtime", ("fleet.vehicles.origins_m=[[0, 0], [0, 10]]",), vehicles="external",
                 external_urls=("tcp://127.0.0.1:25760", "tcp://127.0.0.1:25770"))
    # when agent 2's command line is built
    argv = FleetCommands().agent(plan, 2)
    # then it connects to its URL, knows where its vehicle's origin is, and keeps its own tlog
    assert argv[argv.index("--vehicle") + 1] == "tcp://127.0.0.1:25770"
    assert "--spawn=0,10" in argv
    assert argv[argv.index("--tlog") + 1] == "/o/tlogs/agent-2.api.tlog"


def test_that_every_companion_records_its_ticks_beside_its_log() -> None:
    for source in ("stubs", "external"):
        argv = FleetCommands().agent(_plan("lockstep", vehicles=source, external_urls=("tcp://127.0.0.1:1", "tcp://127.0.0.1:2")), 2)
        assert argv[argv.index("--ticks-log") + 1] == "/o/logs/agent-2.ticks.csv"


def test_that_the_world_gets_no_control_channel_without_stubs() -> None:
    # given no vehicle simulator to step
    argv = FleetCommands().world(_plan("realtime"), None)
    # then the world is not pointed at one
    assert "--vehicles-control" not in argv


def test_that_the_stubs_take_the_scenarios_autopilot_profile() -> None:
    argv = FleetCommands().sim_vehicles(_plan(stub_autopilot="ardupilot"))
    assert argv[argv.index("--autopilot") + 1] == "ardupilot"


def test_that_a_realtime_priority_reaches_every_companion_and_only_when_asked() -> None:
    assert "--rt-priority" not in FleetCommands().agent(_plan("realtime"), 1)
    argv = FleetCommands().agent(_plan("realtime", rt_priority=20), 1)
    assert argv[argv.index("--rt-priority") + 1] == "20"


def test_that_a_ground_station_gets_every_stubs_gcs_link_from_an_ephemeral_port() -> None:
    argv = FleetCommands().sim_vehicles(_plan("realtime", gcs=("127.0.0.1", 24550)))
    i = argv.index("--gcs-host")
    assert argv[i:i + 6] == ["--gcs-host", "127.0.0.1", "--gcs-port", "24550", "--gcs-bind-port", "0"]


@pytest.mark.parametrize(("url", "why"), [
    ("udpout://0.0.0.0:24550", "wildcard"), ("udpout://255.255.255.255:24550", "broadcast"),
    ("udpout://224.0.0.1:24550", "multicast"), ("udpin://127.0.0.1:24550", "must be udpout"),
    ("tcp://127.0.0.1:25760", "must be udpout"), ("udpout://127.0.0.1", "missing HOST:PORT"),
])
def test_that_a_ground_station_url_must_name_one_address_to_send_to(url: str, why: str) -> None:
    with pytest.raises(ValueError, match=why):
        parse_gcs_url(url)
    assert parse_gcs_url("udpout://127.0.0.1:24550") == ("127.0.0.1", 24550)


def test_that_a_lockstep_speedup_reaches_the_world_and_only_when_asked() -> None:
    assert "--speedup" not in FleetCommands().world(_plan(), None)
    argv = FleetCommands().world(_plan(speedup=1.5), None)
    assert argv[argv.index("--speedup") + 1] == "1.5"
    assert "--speedup" not in FleetCommands().agent(_plan(speedup=1.5), 1)
