"""The whole fleet on real SITL autopilots that `up` starts itself: the canonical static scenario
within SCENARIOS.md's realtime tolerance, and a companion killed in flight. Skipped, saying how to
run them, without a SITL binary (tests/sitl_helpers.py)."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from fleet_checks import (GroundStation, assert_within_realtime_tolerance, log_times, missed_tick_fractions, result_of,
                          sim_result, up, worst_neighbour_age_s)
from helpers import SCENARIOS
from sitl_helpers import sitl_binary
from test_fleet_survives import kill_at

pytestmark = [pytest.mark.slow, pytest.mark.sitl, pytest.mark.timeout(900)]
SMALL = Path(__file__).resolve().parent / "small_fleet.yaml"
SOURCE = {"ardupilot": "ardupilot-sitl", "px4": "px4-sitl"}
GUIDED = 4


RATE = {"ardupilot": (), "px4": ("run.control_rate_hz=25",)}
"""Seven PX4 SIH take about 1.2 of this machine's 2 cores. With seven companions at 100 Hz the
leader's setpoints stalled past COM_OF_LOSS_T and PX4 failed it safe to Return; at 50 Hz the fleet
reached the source (60.66 s against 61.11) but every companion missed 36-43 % of its deadlines. At
25 Hz they missed 2-12 of ~1 555 ticks in one run and 15-21 % in another a quarter of an hour later
(the same idle machine: its host's share varies), and the law's figures hardly move with the rate (the simulator: 61.11 s
at 100, 50 and 25 Hz, formation RMS 0.9158 / 0.9160 / 0.9165 m). The simulator runs at the same rate."""
@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_that_the_static_scenario_on_seven_real_autopilots_is_within_the_realtime_tolerance(tmp_path, autopilot) -> None:
    binary = sitl_binary(autopilot)
    out = tmp_path / "run"
    overrides = [arg for o in RATE[autopilot] for arg in ("--set", o)]
    done = up(SCENARIOS / "static.yaml", out, "realtime", "--vehicles", SOURCE[autopilot], "--sitl-binary", str(binary),
              *overrides)
    assert done.returncode == 0, done.stderr[-3000:]
    result = result_of(out)
    assert result["vehicles"]["source"] == SOURCE[autopilot] and len(result["vehicles"]["instances"]) == 7
    assert_within_realtime_tolerance(result, sim_result("static_mapf", RATE[autopilot]), worst_neighbour_age_s(out, 7))
    missed = missed_tick_fractions(out, 7)
    print(f"FIGURES sitl {autopilot} x7: reached in {result['seeking_time_s']} s, formation RMS "
          f"{result['formation_rms_error_m']['final']:.3f} m, ticks missed per companion "
          f"{min(missed.values()):.1%}-{max(missed.values()):.1%}")


def test_that_an_arducopter_whose_companion_is_killed_holds_and_the_fleet_goes_on(tmp_path) -> None:
    binary = sitl_binary("ardupilot")
    out = tmp_path / "run"
    seen: dict[str, float] = {}
    # given four real ArduCopters flying the fleet, watched by a ground station, and agent 4's
    # companion killed 5 s after release (one restart allowed)
    with GroundStation(ask_positions=True) as gcs:
        done = up(SMALL, out, "realtime", "--vehicles", "ardupilot-sitl", "--sitl-binary", str(binary),
                  "--gcs", gcs.url, "--restart-agents", "1", "--set", "fleet.altitude_m=4",
                  "--set", "source.start_m=[40.0, 8.0]", on_start=kill_at(5.0, "agent-4", seen, group=False))
    # then the fleet reached the source, and the run says agent 4 was lost in flight and restarted
    assert done.returncode == 0, done.stderr[-3000:]
    result = result_of(out)
    assert result["reached"] and result["collisions"] == [], result
    assert any("agent-4 exited with code -9 in flight; restarting it" in n for n in result["notes"]), result["notes"]
    # and agent 4's ArduCopter stayed in GUIDED without its companion, flying its last setpoint
    # (GUID_TIMEOUT stops it after 3 s: tests/mavlink/test_sitl_vehicle.py), until the restarted
    # companion took it over in flight
    rejoined = next(t for t in log_times(out / "logs" / "agent-4.restart1.log", r"agent 4: ready") if t > seen["killed"])
    alone = [(t - seen["killed"], math.hypot(vn, ve), mode) for t, vn, ve, mode in gcs.positions.get(4, [])
             if seen["killed"] < t < rejoined]
    print(f"FIGURES sitl kill: rejoined {rejoined - seen['killed']:.2f} s after the kill; alone: "
          + ", ".join(f"{dt:.1f} s {speed:.2f} m/s mode {mode}" for dt, speed, mode in alone[::5]))
    assert alone and all(mode == GUIDED for _, _, mode in alone), alone


PX4_SIH_RESIDUAL = 0.07
"""PX4 SIH's 4-agent run is not held to SCENARIOS.md's 1 %: over nine runs on this machine it
reached the source in 16.34-18.18 s against the simulator's 17.43 (-6.3 % to +4.3 %), and over
fourteen more 16.68-18.58 s (-4.3 % to +6.6 %, mean +0.2 %), formation RMS 0.09-0.34 m (simulator
0.12). ArduCopter SITL flies the same run within 0.3 %. The capture is judged on PX4's EKF
position; judged again on SIH's ground truth from the ulogs (mass_fleet/report/px4_truth.py;
docs/autopilots.md, "The 4-agent residual: estimator or not") the fourteen runs scatter more, not
less: 16.20-19.10 s (-7.1 % to +9.6 %; std 0.89 s against 0.58 s). The EKF's error at the
capture moves a run's time by -1.18 to +0.86 s, but it adds to the spread; it does not make it.
Neither do the companions' timing nor the realtime machinery: the identified PX4 stubs (PX4's
controller and SIH's drag, no estimator) fly it within 0.3 % in realtime on the same loaded
machine. What scatters is PX4 SIH's flight itself, most likely its estimator in the loop (in flight
0.11-0.42 m and 0.18-0.57 m/s rms off the truth, which PX4's position and velocity loops and the
law's sensing act on); that is not shown. This test holds the run to the residual measured, so
that a change that makes it worse shows; judging on truth would need about 10 %."""
PX4_SIH_FORMATION_RESIDUAL_M = 0.25
"""The same run's final formation RMS, against the simulator's 0.12 m: 0.09-0.34 m over the 23 runs
above and 0.28 m in a later one (docs/autopilots.md), so at most 0.22 m off; a bound of 0.15 m was
exceeded by 4 of those 24 runs, PX4's own scatter and not a change."""


def four_agent_run(tmp_path: Path, autopilot: str) -> tuple[dict, dict, float]:
    """The run that took PX4 SIH 72 % longer than the simulator when the companion sent velocity +
    acceleration (../shared/autopilots), now flown as a reference on PX4 (docs/autopilots.md):
    its result, the simulator's and the worst neighbour-data age."""
    binary = sitl_binary(autopilot)
    out = tmp_path / "run"
    low = ("fleet.altitude_m=4",)
    done = up(SMALL, out, "realtime", "--vehicles", SOURCE[autopilot], "--sitl-binary", str(binary), "--set", low[0])
    assert done.returncode == 0, done.stderr[-3000:]
    result = result_of(out)
    forms = {f["form"] for f in result["vehicles"]["setpoint_forms"].values()}
    assert forms == {"reference" if autopilot == "px4" else "velocity_accel"}
    return result, sim_result(SMALL, low), worst_neighbour_age_s(out, 4)


def test_that_the_four_agent_run_on_arducopter_is_within_the_realtime_tolerance(tmp_path) -> None:
    assert_within_realtime_tolerance(*four_agent_run(tmp_path, "ardupilot"))


def test_that_the_four_agent_run_on_px4_sih_is_within_its_measured_residual(tmp_path) -> None:
    result, sim, _ = four_agent_run(tmp_path, "px4")
    assert result["reached"] and result["collisions"] == []
    assert abs(result["seeking_time_s"] - sim["seeking_time_s"]) <= PX4_SIH_RESIDUAL * sim["seeking_time_s"], result["seeking_time_s"]
    assert abs(result["formation_rms_error_m"]["final"] - sim["formation_final"]) <= PX4_SIH_FORMATION_RESIDUAL_M, \
        result["formation_rms_error_m"]
