"""The straightforward simulator the benchmark measures against: one agent at a time.

It computes the same law as :mod:`mass_fleet.sim.simulator` (MODEL.md) the way one would write it
first: a Python loop over agents, ``np.linalg.lstsq`` per agent per tick, a loop over obstacles
and neighbours, and the run's figures checked agent by agent every physics step. It shares no
code with the core on purpose (only the scenario loader), so the benchmark also cross-checks the
vectorised figures. No noise (the static scenario has none).
"""

from __future__ import annotations

import math

import numpy as np

from mass_fleet.config import build
from mass_fleet.config.models import Scenario


def run_baseline(scenario: Scenario) -> dict[str, float | None]:
    n = scenario.fleet.agent_count
    g = scenario.control.gains
    av = scenario.control.avoidance
    sh = scenario.control.shrink
    tc = scenario.run.control_period_s
    dt = scenario.run.dt_s
    field = build.source_field(scenario)
    obstacles = build.obstacles(scenario)
    graph = build.scenario_graph(scenario)
    offsets = build.formation_offsets(scenario)
    pos = build.start_positions(scenario)
    vel = np.zeros((n, 2))
    filt = np.zeros((n, 2))
    est = np.zeros((n, 2))
    err = np.zeros((n, 2))
    scale, target = 1.0, 1.0
    seeking = None
    leader_min = [math.inf] * obstacles.count
    substeps = round(tc / dt)
    step = 0
    while step * dt < scenario.run.duration_s and seeking is None:
        t = step * dt
        centre, widths = field.centre(t), field.widths(t)
        obs_c = obstacles.centres(t)
        psi = [float(field.value(pos[i], t)) for i in range(n)]
        d_lead = min(float(np.linalg.norm(pos[0] - obs_c[k])) - obstacles.radii_m[k] for k in range(obstacles.count))
        if d_lead <= sh.d0_m:
            target = sh.zeta
        elif d_lead > sh.d0_m + sh.d0_hysteresis_m:
            target = 1.0
        scale += max(-sh.rate_per_s * tc, min(sh.rate_per_s * tc, target - scale))
        accel = np.zeros((n, 2))
        new_err = np.zeros((n, 2))
        for i in range(n):
            nbrs = graph.neighbours[i]
            a = np.array([pos[j] - pos[i] for j in nbrs])
            b = np.array([psi[j] - psi[i] for j in nbrs])
            sol, _, rank, sv = np.linalg.lstsq(a, b, rcond=None)
            if rank == 2 and sv[-1] >= 1e-6 * sv[0]:
                est[i] = sol
            e_i = est[i] - filt[i]
            rate = (1 + len(nbrs)) * e_i
            for j in nbrs:
                rate = rate + (e_i - err[j])
            new_err[i] = e_i
            filt_i = filt[i] + tc * g.beta * rate
            formation = np.zeros(2)
            for j in nbrs:
                formation += scale * (offsets[i] - offsets[j]) - (pos[i] - pos[j])
            rep = np.zeros(2)
            rho_t = float(np.linalg.norm(pos[i] - centre)) if scenario.source.range_beacon else 1.0
            for k in range(obstacles.count):
                diff = pos[i] - obs_c[k]
                dist = float(np.linalg.norm(diff))
                rho = max(dist - obstacles.radii_m[k], av.rho_floor_m)
                if rho > av.rho0_m:
                    continue
                unit = diff / dist
                if av.method == "mapf":
                    rep += g.k_rep * (1 / rho - 1 / av.rho0_m) * rho_t / rho**2 * unit
                else:
                    ccw = np.array([-unit[1], unit[0]])
                    side = 1.0 if float(ccw @ filt_i) >= 0 else -1.0
                    rep += av.k_rep_vapf * (1 - rho / av.rho0_m) / rho**2 * unit
                    rep += av.k_vir * (1 / rho - 1 / av.rho0_m) * side * ccw
            u = g.k_F * formation + g.k_v * (filt_i - g.gamma * vel[i]) + g.k_r * rep
            norm = float(np.linalg.norm(u))
            if norm > scenario.fleet.limits.accel_max_m_s2:
                u = u * scenario.fleet.limits.accel_max_m_s2 / norm
            accel[i] = u
            filt[i] = filt_i
        err = new_err
        for _ in range(substeps):
            for i in range(n):
                v_new = vel[i] + accel[i] * dt
                speed = float(np.linalg.norm(v_new))
                if speed > scenario.fleet.limits.speed_max_m_s:
                    v_new = v_new * scenario.fleet.limits.speed_max_m_s / speed
                pos[i] = pos[i] + 0.5 * (vel[i] + v_new) * dt
                vel[i] = v_new
            step += 1
            ts = step * dt
            obs_now = obstacles.centres(ts)
            for k in range(obstacles.count):
                edge = float(np.linalg.norm(pos[0] - obs_now[k])) - obstacles.radii_m[k]
                leader_min[k] = min(leader_min[k], edge)
            if seeking is None and float(np.linalg.norm(pos[0] - field.centre(ts))) <= scenario.run.capture_radius_m:
                seeking = ts
    return {"seeking_time_s": seeking, **{f"leader_min_{name}": v for name, v in zip(obstacles.names, leader_min)}}
