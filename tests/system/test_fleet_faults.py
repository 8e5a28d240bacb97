"""Bring-up against a vehicle that will not fly, and a neighbour that never appears."""

from __future__ import annotations

import json

import numpy as np
import pytest

from helpers import SCENARIOS
from mass_fleet.agent.neighbours import neighbour_data
from mass_fleet.comms.endpoint_base import Received
from mass_fleet.comms.messages import AgentState
from mass_fleet.config import build, load_scenario
from mass_fleet.core.law import AgentMemory, Perception, agent_tick
from mass_fleet.launch.plan import FleetCommands
from mass_fleet.launch.supervisor import FleetOptions, run_fleet


class VehiclesWithoutPosition(FleetCommands):
    """sim-vehicles whose estimator never gets a position (PX4 then refuses OFFBOARD and arming),
    and companions that wait 20 s for it instead of 90 (the test's time, not a different path)."""

    def sim_vehicles(self, plan):  # type: ignore[no-untyped-def]
        return [*super().sim_vehicles(plan), "--ekf-delay-s", "100000"]

    def agent(self, plan, agent_id):  # type: ignore[no-untyped-def]
        return [*super().agent(plan, agent_id), "--preflight-timeout", "20"]


@pytest.mark.slow
def test_that_a_vehicle_that_never_passes_its_preflight_checks_stops_the_fleet_with_a_clear_error(tmp_path):
    # given vehicles that never have a local position (their pre-arm checks never pass; PX4 would
    # refuse OFFBOARD and arming, which tests/mavlink/test_against_stub.py shows without the wait)
    scenario = SCENARIOS / "static.yaml"
    # when the fleet is brought up
    outcome = run_fleet(scenario, ["run.duration_s=5"], "lockstep", tmp_path / "run",
                        options=FleetOptions(handle_signals=False), commands=VehiclesWithoutPosition())
    # then the run fails, naming the agent and the refusal, and every process is stopped
    assert outcome.outcome == "failed"
    assert outcome.failed_process is not None  # the world or the agent itself, whichever notices first
    text = " ".join(outcome.last_lines)
    assert "agent" in text and "failed" in text
    assert "PREFLIGHT failed: timed out after 20 s waiting for the pre-arm checks" in text
    run = json.loads((tmp_path / "run" / "run.json").read_text())
    assert run["outcome"] == "failed"
    assert all(p["exit_code"] is not None for p in run["processes"])


def _state(j: int, pos, psi: float, tick: int = 5) -> Received:
    return Received(AgentState(j, 1, tick, 0.05, tuple(pos), (0.0, 0.0), psi, (0.0, 0.0)), 0.0)


def test_that_a_neighbour_that_never_appears_leaves_the_rest_of_the_stencil():
    # given agent 1 of the wheel with only five of its six neighbours reporting
    scenario = load_scenario(SCENARIOS / "static.yaml")
    offsets = build.formation_offsets(scenario)
    field = build.source_field(scenario)
    slots = [2, 3, 4, 5, 6, 7]
    received = {j: _state(j, offsets[j - 1], float(field.value(offsets[j - 1], 0.0))) for j in slots if j != 4}
    nbrs = neighbour_data(slots, offsets[1:], received, 0.05, tick=5)
    # then the missing one is an absent edge and the gradient comes from the other five
    assert list(nbrs.valid) == [True, True, False, True, True, True]
    me = Perception(offsets[0], np.zeros(2), float(field.value(offsets[0], 0.0)), 68.0, np.zeros((0, 2)), np.zeros(0),
                    np.zeros(0, dtype=bool))
    out = agent_tick(me, offsets[0], nbrs, AgentMemory.zeros(), 1.0, build.law_params(scenario))
    assert out.gradient_well_posed
    g_true = np.array([field.value(np.array([1e-4, 0]), 0.0) - field.value(np.array([-1e-4, 0]), 0.0),
                       field.value(np.array([0, 1e-4]), 0.0) - field.value(np.array([0, -1e-4]), 0.0)]) / 2e-4
    assert np.allclose(out.memory.estimate, g_true, rtol=0.05)
    # and a state of another tick does not count in lockstep
    stale = dict(received)
    stale[2] = _state(2, offsets[1], 0.0, tick=4)
    assert not neighbour_data(slots, offsets[1:], stale, 0.05, tick=5).valid[0]


def test_that_old_data_counts_as_missing_in_realtime():
    scenario = load_scenario(SCENARIOS / "static.yaml")
    offsets = build.formation_offsets(scenario)
    fresh = Received(AgentState(2, 1, -1, 1.0, (5.0, 0.0), (1.0, 0.0), 1.0, (0.0, 0.0)), received_at_s=10.0)
    old = Received(AgentState(3, 1, -1, 0.2, (2.5, 4.3), (0.0, 0.0), 1.0, (0.0, 0.0)), received_at_s=9.0)
    nbrs = neighbour_data([2, 3], offsets[1:3], {2: fresh, 3: old}, 1.02, now_s=10.02, max_age_s=0.5)
    assert list(nbrs.valid) == [True, False]
    # the formation term sees the neighbour where it is now: r_j + v_j (t - t_j)
    assert np.allclose(nbrs.positions_now_m[0], [5.02, 0.0]) and np.allclose(nbrs.sample_positions_m[0], [5.0, 0.0])
