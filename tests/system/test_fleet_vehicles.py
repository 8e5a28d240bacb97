"""What the companions fly is a URL: the stubs' ArduPilot profile, and PX4-profile vehicles the fleet
did not start (`up --vehicles external`), as PX4/ArduPilot SITL or a real airframe would be flown."""

from __future__ import annotations

from pathlib import Path

import pytest

from external_vehicles import ExternalStubs
from fleet_checks import assert_within_fleet_tolerance, result_of, sim_result, tlog_frames, up
from mass_fleet.config import build, load_scenario

pytestmark = pytest.mark.slow

SMALL = Path(__file__).resolve().parent / "small_fleet.yaml"


def test_that_the_fleet_flies_ardupilot_vehicles_guided_with_takeoff_and_matches_the_simulator(tmp_path):
    out = tmp_path / "run"
    # given the built-in stubs with the ArduCopter profile (GUIDED, takeoff first, GUID_TIMEOUT, EKF delay)
    done = up(SMALL, out, "lockstep", "--set", "fleet.vehicles.autopilot=ardupilot")
    # then every companion detected ArduPilot from its HEARTBEAT and used the GUIDED + takeoff bring-up
    assert done.returncode == 0, done.stderr[-3000:]
    for i in range(1, 5):
        log = (out / "logs" / f"agent-{i}.log").read_text()
        assert "(ardupilot)" in log and "switching to GUIDED" in log and "NAV_TAKEOFF" in log, log[-2000:]
    # and the run gives the simulator's figures (lockstep tolerance)
    assert_within_fleet_tolerance(result_of(out), sim_result(SMALL), moving=False)


def test_that_the_fleet_flies_external_px4_vehicles_at_their_urls(tmp_path):
    scenario = load_scenario(SMALL)
    # given PX4-profile vehicles started outside the fleet, booted 3 m west of their agents' start points
    origins = [(float(n), float(e) - 3.0) for n, e in build.start_positions(scenario)]
    out = tmp_path / "run"
    with ExternalStubs(origins, tmp_path / "stubs.log") as stubs:
        # when `up --vehicles external` flies them (their URLs and origins in fleet.vehicles)
        done = up(SMALL, out, "realtime", "--vehicles", "external", "--set", "fleet.altitude_m=4",
                  "--set", f"fleet.vehicles.urls=[{', '.join(stubs.urls)}]",
                  "--set", f"fleet.vehicles.origins_m=[{', '.join(f'[{n}, {e}]' for n, e in origins)}]")
    assert done.returncode == 0, done.stderr[-3000:]
    # then no stub was started by the fleet, each companion kept the link's tlog with its setpoints,
    result = result_of(out)
    assert result["measured_from"] == "companion telemetry (states.csv)"
    tlogs = sorted((out / "tlogs").glob("agent-*.tlog"))
    assert len(tlogs) == 4
    assert all(len(tlog_frames(t, "SET_POSITION_TARGET_LOCAL_NED")) >= result["ticks"] for t in tlogs)
    # and the fleet, having flown 3 m east to its start points first, gives the simulator's figures:
    # distances as SCENARIOS.md's realtime tolerance; the seeking time within 2 %, not 1 %, because a
    # realtime bring-up leaves each vehicle up to 0.25 m from its start, ~1 % of this 17 s run
    sim = sim_result(SMALL)
    assert result["reached"] and result["collisions"] == []
    assert abs(result["seeking_time_s"] - sim["seeking_time_s"]) <= 0.02 * sim["seeking_time_s"], result
    for o, (lead, whole) in zip(result["obstacles"], sim["obstacles"], strict=True):
        assert abs(o["leader_min_edge_distance_m"] - lead) <= 0.10 and abs(o["fleet_min_edge_distance_m"] - whole) <= 0.15
    print(f"FIGURES external px4: seeking {result['seeking_time_s']} s vs sim {sim['seeking_time_s']} s")
