"""run.mcap and trajectory_wide.csv of a simulator run and of a fleet run, read back with their own
libraries (mcap's reader, the csv module) and checked against result.json and trajectory.csv."""

from __future__ import annotations

import json
import logging
import math
import sys
from pathlib import Path

import numpy as np
import pytest
from run_files import assert_mcap_matches_the_run, assert_wide_csv_matches_the_run, read_mcap

from mass_fleet.agent.tick_log import TickLog
from mass_fleet.config import build, parse_scenario
from mass_fleet.report.fleet_result import write_fleet_outputs
from mass_fleet.report.run_output import write_sim_outputs
from mass_fleet.sim.simulator import simulate

SCENARIO_YAML = """
name: synthetic_line
description: three agents in a triangle past one fixed and one moving obstacle
run: {dt_s: 0.05, control_rate_hz: 10, duration_s: 40, stop_at_capture: true, capture_radius_m: 1.05, seed: 0}
source:
  gaussians:
    - {amplitude: 20.0, sigma_x_m: 20.0, sigma_y_m: 20.0}
  start_m: [30.0, 0.0]
  speed_m_s: 0.0
obstacles:
  - {name: Fixed, centre_m: [15.0, 6.0], radius_m: 2.0}
  - {name: Mover, centre_m: [22.0, -10.0], radius_m: 1.5, velocity_m_s: [0.0, 0.4], end_m: [22.0, -4.0]}
fleet:
  formation_m: [[0.0, 0.0], [-2.0, 2.0], [-2.0, -2.0]]
  start_m: [0.0, 0.0]
  edges: [[1, 2], [1, 3], [2, 3]]
control:
  gains: {k_F: 0.5, k_v: 6.0, k_rep: 0.01, k_r: 1.0, gamma: 0.5, beta: 1.0}
  avoidance: {method: mapf}
  shrink: {zeta: 0.5}
"""


@pytest.fixture(scope="module")
def scenario():
    return parse_scenario(SCENARIO_YAML)


@pytest.fixture(scope="module")
def sim_run(scenario, tmp_path_factory):
    out = tmp_path_factory.mktemp("sim")
    batch = simulate(scenario, record=True)
    written = write_sim_outputs(scenario, batch, out)
    return out, batch, written


def test_that_a_simulator_run_writes_the_wide_csv_and_the_mcap_beside_the_long_csv(sim_run) -> None:
    out, batch, written = sim_run
    assert {p.name for p in written} >= {"result.json", "trajectory.csv", "trajectory_wide.csv", "run.mcap"}
    assert batch.figures[0].reached  # else the capture checks below check nothing
    assert_wide_csv_matches_the_run(out)


def test_that_the_simulators_mcap_holds_its_states_setpoints_and_figures(sim_run, scenario) -> None:
    out, batch, _ = sim_run
    run = assert_mcap_matches_the_run(out, scenario.run.capture_radius_m)
    result = json.loads((out / "result.json").read_text())
    # every sample is kept at this dt (0.05 s = the state rate), so the minima are the result's own
    for o in result["obstacles"]:
        assert min(m[o["name"]]["fleet_edge_m"] for _, m in run.messages["/obstacles"]) == \
            pytest.approx(o["fleet_min_edge_distance_m"], abs=2e-6)
    # one control message per tick flown, at t = k Tc, each the velocity_accel setpoint v + u Tc
    period = scenario.run.control_period_s
    ticks = math.ceil(round(result["duration_s"] / period, 6))
    for i in (1, 2, 3):
        control = run.messages[f"/agent{i}/control"]
        assert [t for t, _ in control] == [round(k * period * 1e9) for k in range(ticks)]
        assert [m["tick"] for _, m in control] == list(range(ticks))
        for _, m in control:
            assert m["setpoint_vn_m_s"] == pytest.approx(m["vn_m_s"] + m["accel_n_m_s2"] * period, abs=2e-6)
            assert m["setpoint_ve_m_s"] == pytest.approx(m["ve_m_s"] + m["accel_e_m_s2"] * period, abs=2e-6)
            # the simulator's bus is ideal: both neighbours' samples are this tick's
            assert m["neighbours_used"] == 2 and set(m["neighbour_ages_s"].values()) == {0.0} and m["phase"] == "run"
    # and the recorded accelerations are the ones that flew: the state one tick on is v + u Tc
    state = {t: m for t, m in run.messages["/agent2/state"]}
    t0, m0 = run.messages["/agent2/control"][40]
    assert state[t0 + round(period * 1e9)]["vn_m_s"] == pytest.approx(m0["setpoint_vn_m_s"], abs=1e-5)
    # the 3D scene: every agent, every obstacle and the source, in the enu frame
    _, scene = run.messages["/scene"][-1]
    assert {e["id"] for e in scene["entities"]} == {"agent1", "agent2", "agent3", "formation", "source",
                                                    "obstacle/Fixed", "obstacle/Mover"}
    agent1 = next(e for e in scene["entities"] if e["id"] == "agent1")["spheres"][0]["pose"]["position"]
    last = run.messages["/agent1/state"][-1][1]
    assert (agent1["x"], agent1["y"], agent1["z"]) == (last["e_m"], last["n_m"], scenario.fleet.altitude_m)
    assert [m["message"] for _, m in run.messages["/log"]][-1] == "run ended: captured"


def test_that_without_the_mcap_library_the_run_is_written_without_run_mcap_and_says_so(
        scenario, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture) -> None:
    batch = simulate(scenario.model_copy(update={"run": scenario.run.model_copy(update={"duration_s": 2.0})}), record=True)
    monkeypatch.setitem(sys.modules, "mcap", None)
    monkeypatch.setitem(sys.modules, "mcap.writer", None)
    with caplog.at_level(logging.WARNING, logger="mass_fleet.report"):
        written = write_sim_outputs(scenario, batch, tmp_path)
    assert not (tmp_path / "run.mcap").exists() and (tmp_path / "run.mcap") not in written
    assert {"result.json", "trajectory.csv", "trajectory_wide.csv"} <= {p.name for p in written}
    assert [r.getMessage() for r in caplog.records] == [
        "run.mcap not written: the mcap library is not installed (pip install 'mass-fleet[report]')"]


def _fake_fleet_run(scenario, out: Path) -> None:
    """What a lockstep fleet leaves: the vehicles' truth (every agent flying north at 2 m/s from its
    start, 50 Hz), world.json, and the tick logs of agents 1 and 2 (agent 2 silent 1-2 s; agent 3 none)."""
    release, dt, n = 2.0, 0.02, 3
    t = np.round(np.arange(0, round((release + 20.0) / dt) + 1) * dt, 6)
    flying = np.maximum(t - release, 0.0)
    rows = [f"{tk:.6f},{i + 1},{2.0 * fk:.6f},0.000000,-10.000000,{2.0 if tk >= release else 0.0:.6f},0.000000,0.000000"
            for tk, fk in zip(t, flying, strict=True) for i in range(n)]
    (out / "truth.csv").write_text("t_s,sysid,n_m,e_m,d_m,vn_m_s,ve_m_s,vd_m_s\n" + "\n".join(rows) + "\n")
    period = scenario.run.control_period_s
    ticks = int(20.0 / period)
    (out / "world.json").write_text(json.dumps({
        "schema": "mass-fleet/world/1", "clock": "lockstep", "tick_period_s": period, "release_vehicle_time_s": release,
        "end_reason": "captured", "ticks": ticks, "end_t_s": 20.0, "end_vehicle_time_s": None,
        "scale": [[round(k * period, 6), 1.0] for k in range(ticks)]}))
    starts = build.start_positions(scenario)
    for agent, neighbours in ((1, [2, 3]), (2, [1, 3])):
        log = TickLog(out / "logs" / f"agent-{agent}.ticks.csv", neighbours)
        for k in range(ticks):
            tk = k * period
            if agent == 2 and 1.0 < tk < 2.0:
                continue
            pos = (starts[agent - 1][0] + 2.0 * tk, starts[agent - 1][1])
            log.record(tk, k, "run", pos, (2.0, 0.0), (0.0, 0.0), (2.0, 0.0), 1.0, 2, [0.0, 0.0])
        log.close()


def test_that_a_fleet_run_writes_them_too_with_each_companions_ticks(scenario, tmp_path: Path) -> None:
    # given a fleet run's logs where one companion kept no tick log and one fell silent for a second
    _fake_fleet_run(scenario, tmp_path)
    # when the fleet's outputs are written
    figures, written = write_fleet_outputs(scenario, tmp_path, "lockstep", build.start_positions(scenario))
    # then the wide CSV and the MCAP agree with its result.json and trajectory.csv
    assert {p.name for p in written} >= {"trajectory_wide.csv", "run.mcap"}
    assert figures.reached
    assert_wide_csv_matches_the_run(tmp_path)
    run = assert_mcap_matches_the_run(tmp_path, scenario.run.capture_radius_m, agents_with_ticks={1, 2})
    # the control channels are the tick logs' rows before the end of the run, and the silence is logged
    end_ns = round(figures.duration_s * 1e9)
    control = run.messages["/agent1/control"]
    assert control[-1][0] < end_ns <= control[-1][0] + round(scenario.run.control_period_s * 1e9)
    assert len(run.messages["/agent2/control"]) == len(control) - 9
    assert [m["message"] for _, m in run.messages["/log"] if m["level"] == 3] == ["agent 2: no control tick for 1.00 s"]
    assert read_mcap(tmp_path / "run.mcap").messages["/agent2/control"][0][1]["neighbour_ages_s"] == {"agent1": 0.0, "agent3": 0.0}


def test_that_reading_an_mcap_back_names_each_message_that_breaks_its_schema(tmp_path: Path) -> None:
    from mcap.writer import Writer

    from mass_fleet.report.foxglove_schemas import SCHEMAS, log_message, schema_bytes

    # given a foxglove.Log channel with one good message, one whose level is past the schema's
    # maximum and one without its text
    good = log_message(1_000_000_000, "info", "agent 1 reached the source", "world")
    too_high = {**good, "level": 9}
    no_text = {k: v for k, v in good.items() if k != "message"}
    with (tmp_path / "run.mcap").open("wb") as fh:
        writer = Writer(fh)
        writer.start()
        schema = writer.register_schema("foxglove.Log", "jsonschema", schema_bytes("foxglove.Log", SCHEMAS["foxglove.Log"]))
        channel = writer.register_channel("/log", "json", schema)
        for k, message in enumerate((good, too_high, no_text)):
            writer.add_message(channel, log_time=k, data=json.dumps(message).encode(), publish_time=k)
        writer.finish()
    # when it is read back
    run = read_mcap(tmp_path / "run.mcap")
    # then every message is there, and the two bad ones are named, each for what it breaks
    assert len(run.messages["/log"]) == 3
    assert len(run.problems) == 2, run.problems
    assert "level" in run.problems[0] and "5" in run.problems[0], run.problems
    assert "message" in run.problems[1], run.problems
    assert all(p.startswith("/log: ") for p in run.problems)
