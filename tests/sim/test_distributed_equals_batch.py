"""The simulator's compiled loop computes exactly what agents computing alone would compute."""

import numpy as np

from helpers import SCENARIOS
from mass_fleet.config import build, load_scenario
from mass_fleet.core.dynamics import integrate
from mass_fleet.core.law import AgentMemory, NeighbourData, Perception, agent_tick
from mass_fleet.core.sensing import perceive_obstacles, sensor_noise_stream, source_range
from mass_fleet.core.world import gaussian_sum
from mass_fleet.core.formation import shrink_step
from mass_fleet.sim.simulator import simulate


def test_that_per_agent_calls_reproduce_the_simulator_bit_for_bit():
    # given a noisy gap-layout scenario (shrink, VAPF, moving obstacle) run for 4 s
    scenario = load_scenario(SCENARIOS / "shrink_move_vapf.yaml", ["run.duration_s=4", "source.sensor_noise=0.02"])
    batch = simulate(scenario, record=True)
    # when every agent runs the law itself, one call per agent per tick, with only its neighbours' data
    p = build.law_params(scenario)
    src, obs = build.source_field(scenario), build.obstacles(scenario)
    graph, offsets = build.scenario_graph(scenario), build.formation_offsets(scenario)
    n = len(offsets)
    pos, vel = build.start_positions(scenario), np.zeros((n, 2))
    memory = [AgentMemory.zeros() for _ in range(n)]
    noise = sensor_noise_stream(scenario.run.seed)
    scale = target = 1.0
    for step in range(400):
        t = step * scenario.run.dt_s
        c, widths, oc = src.centre(t), src.widths(t), obs.centres(t)
        draws = noise.standard_normal(n)  # one per agent per tick, agent 1 first
        psi = np.array([gaussian_sum(src.amplitudes, widths, c[0], c[1], *pos[i]) + 0.02 * draws[i] for i in range(n)])
        perceived = np.zeros((n, obs.count), bool)
        edges = [perceive_obstacles(pos[i, 0], pos[i, 1], oc, obs.radii_m, np.inf, perceived[i]) for i in range(n)]
        scale, target = shrink_step(scale, target, edges[0], p.shrink_zeta, p.shrink_d0_m, p.shrink_hysteresis_m,
                                    p.shrink_rate_per_s, p.period_s)
        accel, new_memory = np.zeros((n, 2)), []
        for i in range(n):
            nb = list(graph.neighbours[i])
            me = Perception(pos[i], vel[i], psi[i], source_range(*pos[i], *c, True), oc, obs.radii_m, perceived[i])
            data = NeighbourData(pos[nb], psi[nb], pos[nb], np.array([memory[j].consensus_error for j in nb]),
                                 offsets[nb], np.ones(len(nb), bool))
            out = agent_tick(me, offsets[i], data, memory[i], scale, p)
            accel[i] = out.accel_m_s2
            new_memory.append(out.memory)
        memory = new_memory
        for i in range(n):
            pos[i, 0], pos[i, 1], vel[i, 0], vel[i, 1] = integrate(*pos[i], *vel[i], *accel[i], scenario.run.dt_s,
                                                                   scenario.fleet.limits.speed_max_m_s)
    # then the trajectories agree to the last bit
    assert np.array_equal(pos, batch.trajectory.positions_m[400])
    assert np.array_equal(vel, batch.trajectory.velocities_m_s[400])


def test_that_a_sweep_member_equals_the_single_run_with_its_seed():
    scenario = load_scenario(SCENARIOS / "static_mapf.yaml", ["source.sensor_noise=0.05", "run.duration_s=10"])
    sweep = simulate(scenario, seeds=[0, 1, 2, 3])
    single = simulate(load_scenario(SCENARIOS / "static_mapf.yaml",
                                    ["source.sensor_noise=0.05", "run.duration_s=10", "run.seed=2"]))
    assert sweep.figures[2] == single.figures[0]
    assert sweep.figures[1] != sweep.figures[2]  # different seeds, different noise
