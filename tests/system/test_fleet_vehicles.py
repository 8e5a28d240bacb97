"""The stubs' ArduPilot profile flown by the whole fleet. (PX4-profile vehicles the fleet did not
start, `up --vehicles external`, are flown in tests/system/test_fleet_survives.py, over a lossy link.)"""

from __future__ import annotations

from pathlib import Path

import pytest

from fleet_checks import assert_within_fleet_tolerance, result_of, sim_result
from mass_fleet.config import build, load_scenario
from mass_fleet.launch.plan import FleetCommands
from mass_fleet.launch.supervisor import FleetOptions, run_fleet
from mass_fleet.report.fleet_result import write_fleet_outputs

pytestmark = pytest.mark.slow

SMALL = Path(__file__).resolve().parent / "small_fleet.yaml"


class ArduPilotStubs(FleetCommands):
    """The built-in stubs with the ArduCopter profile, whose EKF needs 40 s for a position, as SITL's
    does: HEARTBEAT only until asked, pre-arm checks passed at 22 s, arming FAILED until 40 s."""

    def sim_vehicles(self, plan):  # type: ignore[no-untyped-def]
        return [*super().sim_vehicles(plan), "--ekf-delay-s", "40"]


def test_that_the_fleet_flies_ardupilot_vehicles_guided_with_takeoff_and_matches_the_simulator(tmp_path):
    out = tmp_path / "run"
    # given the stubs' ArduCopter profile: GUIDED, takeoff first, GUID_TIMEOUT, arming refused for 40 s
    overrides = ["fleet.vehicles.autopilot=ardupilot"]
    outcome = run_fleet(SMALL, overrides, "lockstep", out, options=FleetOptions(handle_signals=False),
                        commands=ArduPilotStubs())
    assert outcome.outcome == "completed", (outcome.error, outcome.last_lines)
    scenario = load_scenario(SMALL, overrides)
    write_fleet_outputs(scenario, out, "lockstep", build.vehicle_origins(scenario))
    # then every companion detected ArduPilot from its HEARTBEAT, waited out the EKF with a status line
    # in the vehicle's own words, and used the GUIDED + takeoff bring-up
    for i in range(1, 5):
        log = (out / "logs" / f"agent-{i}.log").read_text()
        assert "(ardupilot)" in log and "switching to GUIDED" in log and "NAV_TAKEOFF" in log, log[-2000:]
        assert "pre-arm checks not passed yet" in log
        # the real autopilot's habits: it streams only what it is asked for, so it is not asked to
        # stop PX4's streams (it would DENY each, tests/mavlink/test_against_stub.py); arming FAILS
        # until the EKF uses its position, and is retried in the vehicle's own words
        assert "off refused" not in log, log[-2000:]
        assert "arming refused (FAILED)" in log and "vehicle says: Arm: Need Position Estimate" in log
    # and the run gives the simulator's figures (lockstep tolerance)
    assert_within_fleet_tolerance(result_of(out), sim_result(SMALL), moving=False)
