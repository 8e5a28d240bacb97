"""In-process simulator: the whole fleet, and many runs of it, without a network.

Every agent's law is the core's :func:`agent_tick_kernel`, called once per control tick with
exactly the data that agent would have received over the bus: its neighbours' samples of this
tick, their consensus errors of the previous tick and the leader's scale. Physics steps at
``run.dt_s`` between ticks under a zero-order hold: the paper's double integrator, or with
``fleet.vehicles.response: identified`` PX4's identified response to the companion's velocity +
acceleration setpoint (core/dynamics.py); the figures are folded in at every physics step. Runs
are independent, so a sweep spreads them over the cores (``numba.prange``).

A recorded run is recorded a chunk at a time (one simulated second): the kernel fills arrays of
one chunk, the simulator hands them to a :class:`Recorder` (the run folder's streaming writers,
report/run_stream.py) and the kernel goes on from its state, so memory does not grow with the run.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from mass_fleet.config import build
from mass_fleet.config.models import Scenario
from mass_fleet.core.dynamics import ResponseParams, clip_norm, integrate, respond
from mass_fleet.core.formation import shrink_step
from mass_fleet.core.jit import COMPILED, kernel, parallel_kernel
from mass_fleet.core.law import LawParams, agent_tick_kernel
from mass_fleet.core.metrics import MetricsAccumulator, MetricsState, RunFigures, copy_run, observe_sample, private_state
from mass_fleet.core.sensing import perceive_obstacles, sensor_noise_stream, source_range
from mass_fleet.core.world import ObstacleParams, SourceParams, gaussian_sum, obstacle_centres_into, source_centre, widths_into

if COMPILED:
    import numba
    from numba import prange
else:  # numba is not installed (the sim extra) or MASS_FLEET_JIT=0: the same loops, interpreted
    prange = range

ProgressCallback = Callable[[float, int], None]
"""Called with (sim time, runs still going) about once per simulated second."""


@dataclass
class Trajectory:
    """Physics-rate samples of one run (recorded for single runs only)."""

    t_s: np.ndarray
    positions_m: np.ndarray
    """(T, N, 2)"""
    velocities_m_s: np.ndarray
    scale: np.ndarray
    source_centres_m: np.ndarray
    """(T, 2)"""
    obstacle_centres_m: np.ndarray
    """(T, M, 2)"""


@dataclass
class TickRecord:
    """What each agent's law sent at every control tick ``k`` of one run, at ``t = k Tc``."""

    accel_m_s2: np.ndarray
    """(K, N, 2) the law's acceleration u (north, east)."""
    velocity_setpoints_m_s: np.ndarray
    """(K, N, 2) the companion's velocity setpoint ``v + u Tc`` that u feeds forward."""


@dataclass
class RecordedChunk:
    """One chunk of a recorded run, as the simulator hands it to a :class:`Recorder`.

    Chunks follow each other without overlap or gap: the first holds the release sample (t = 0),
    every later one starts with the step after the previous one's last. Nothing past the end of
    the run is in them (the steps of a tick flown after the capture are cut off).
    """

    trajectory: Trajectory
    """The physics steps of the chunk."""
    first_tick: int
    """Number of the chunk's first control tick (``t = k Tc``)."""
    ticks: TickRecord
    """(K, N, 2) what the law sent at the chunk's ticks that flew before the end."""
    tick_positions_m: np.ndarray
    """(K, N, 2) each agent's position at each of those ticks (the sample the tick read)."""
    tick_velocities_m_s: np.ndarray
    tick_scale: np.ndarray
    """(K,) the scale each tick computed (it holds over the tick's steps)."""


class Recorder(Protocol):
    """Takes a recorded run chunk by chunk (:func:`simulate`'s ``recorder``)."""

    def record(self, chunk: RecordedChunk) -> None: ...


class _Collector:
    """``record=True``: the chunks joined back into one trajectory and one tick record."""

    def __init__(self) -> None:
        self.chunks: list[RecordedChunk] = []

    def record(self, chunk: RecordedChunk) -> None:
        self.chunks.append(chunk)

    def joined(self) -> tuple[Trajectory, TickRecord]:
        fields = Trajectory.__dataclass_fields__
        trajectory = Trajectory(*(np.concatenate([getattr(c.trajectory, f) for c in self.chunks]) for f in fields))
        ticks = TickRecord(np.concatenate([c.ticks.accel_m_s2 for c in self.chunks]),
                           np.concatenate([c.ticks.velocity_setpoints_m_s for c in self.chunks]))
        return trajectory, ticks


@dataclass
class BatchResult:
    seeds: list[int]
    figures: list[RunFigures]
    trajectory: Trajectory | None
    ticks: TickRecord | None = None
    """Recorded runs only."""


class FleetState:
    """Positions, velocities and the law's memory of every agent of every run (runs first)."""

    def __init__(self, runs: int, start_m: np.ndarray) -> None:
        n = start_m.shape[0]
        self.pos = np.broadcast_to(np.asarray(start_m, dtype=float), (runs, n, 2)).copy()
        self.vel = np.zeros((runs, n, 2))
        self.filtered = np.zeros((runs, n, 2))
        self.estimate = np.zeros((runs, n, 2))
        self.error = np.zeros((runs, n, 2))
        self.scale = np.ones(runs)
        self.target = np.ones(runs)
        self.response = np.zeros((runs, n, 6))
        """Identified response only: per agent the velocity integral, the thrust and the last
        step's acceleration (x, y each)."""


@parallel_kernel
def _run_chunk(
    first_step: int, n_ticks: int, substeps: int, dt: float, total_steps: int,
    src: SourceParams, obs: ObstacleParams, p: LawParams, sensing_range: float, beacon: bool, speed_max: float,
    resp: ResponseParams, index: np.ndarray, slot_valid: np.ndarray, offsets: np.ndarray,
    pos: np.ndarray, vel: np.ndarray, filtered: np.ndarray, estimate: np.ndarray, error: np.ndarray,
    scale: np.ndarray, target: np.ndarray, response: np.ndarray, noise: np.ndarray, ms: MetricsState,
    rec_pos: np.ndarray, rec_vel: np.ndarray, rec_scale: np.ndarray, rec_source: np.ndarray, rec_obstacles: np.ndarray,
    rec_accel: np.ndarray, rec_vsp: np.ndarray,
) -> None:
    """Advance every run by ``n_ticks`` control ticks (fewer once it stops), runs in parallel; a
    recorded run also keeps every physics step's state, source and obstacle centres and every
    tick's law output (``rec_*``), indexed from the chunk's first step (row 0 is left as it is:
    the state the chunk starts from) and first tick."""
    n, k_max, m_obs = pos.shape[1], index.shape[1], obs.radii_m.shape[0]
    record = rec_pos.shape[0] > 0
    for r in prange(pos.shape[0]):
        # Each run works on private copies: threads sharing arrays would contend on their
        # reference counts (atomic updates on every call), which serialised them.
        src_r = SourceParams(
            src.amplitudes.copy(), src.widths0_m.copy(), src.start_m.copy(), src.direction.copy(), src.speed_m_s,
            src.stop_time_s, src.sinusoid_amplitude_m, src.sinusoid_omega_rad_s, src.scaling_period_s,
            src.scaling_factors.copy(),
        )
        obs_r = ObstacleParams(obs.centres0_m.copy(), obs.radii_m.copy(), obs.velocities_m_s.copy(), obs.stop_times_s.copy())
        radii = obs_r.radii_m
        pos_r, vel_r, resp_r = pos[r].copy(), vel[r].copy(), response[r].copy()
        v_sp = np.zeros((n, 2))
        filt_r, est_r, err_r = filtered[r].copy(), estimate[r].copy(), error[r].copy()
        ms_r = private_state(ms)
        copy_run(ms, r, ms_r, 0)
        index_r, valid_r, offsets_r, noise_r = index.copy(), slot_valid.copy(), offsets.copy(), noise[r].copy()
        scale_r, target_r = scale[r], target[r]
        centres = np.zeros((m_obs, 2))
        widths = np.zeros_like(src_r.widths0_m)
        psi = np.zeros(n)
        perceived = np.zeros((n, m_obs), dtype=np.bool_)
        accel = np.zeros((n, 2))
        new_error = np.zeros((n, 2))
        nb_pos = np.zeros((k_max, 2))
        nb_psi = np.zeros(k_max)
        nb_err = np.zeros((k_max, 2))
        nb_off = np.zeros((k_max, 2))
        step = first_step
        for tick in range(n_ticks):
            if step >= total_steps or not ms_r.active[0]:
                break
            t = step * dt
            cx, cy = source_centre(src_r, t)
            widths_into(src_r, t, widths)
            obstacle_centres_into(obs_r, t, centres)
            leader_edge = math.inf
            for i in range(n):
                psi[i] = gaussian_sum(src_r.amplitudes, widths, cx, cy, pos_r[i, 0], pos_r[i, 1]) + noise_r[i, tick]
                edge = perceive_obstacles(pos_r[i, 0], pos_r[i, 1], centres, radii, sensing_range, perceived[i])
                if i == 0:
                    leader_edge = edge
            scale_r, target_r = shrink_step(
                scale_r, target_r, leader_edge, p.shrink_zeta, p.shrink_d0_m, p.shrink_hysteresis_m, p.shrink_rate_per_s,
                p.period_s,
            )
            for i in range(n):
                for k in range(k_max):
                    j = index_r[i, k]
                    nb_pos[k, 0], nb_pos[k, 1] = pos_r[j, 0], pos_r[j, 1]
                    nb_psi[k] = psi[j]
                    nb_err[k, 0], nb_err[k, 1] = err_r[j, 0], err_r[j, 1]
                    nb_off[k, 0], nb_off[k, 1] = offsets_r[j, 0], offsets_r[j, 1]
                rho_t = source_range(pos_r[i, 0], pos_r[i, 1], cx, cy, beacon)
                ux, uy, gx, gy, ghx, ghy, ex, ey, _ = agent_tick_kernel(
                    pos_r[i], vel_r[i], psi[i], rho_t, centres, radii, perceived[i], offsets_r[i],
                    nb_pos, nb_psi, nb_pos, nb_err, nb_off, valid_r[i], filt_r[i], est_r[i], scale_r, p,
                )
                accel[i, 0], accel[i, 1] = ux, uy
                filt_r[i, 0], filt_r[i, 1] = gx, gy
                est_r[i, 0], est_r[i, 1] = ghx, ghy
                new_error[i, 0], new_error[i, 1] = ex, ey
            err_r[:] = new_error  # neighbours read last tick's errors: update only after everyone
            for i in range(n):  # the companion's velocity_accel setpoint: v + u Tc, u as feed-forward
                v_sp[i, 0] = vel_r[i, 0] + accel[i, 0] * p.period_s
                v_sp[i, 1] = vel_r[i, 1] + accel[i, 1] * p.period_s
            if record:
                rec_accel[(step - first_step) // substeps] = accel
                rec_vsp[(step - first_step) // substeps] = v_sp
            for _ in range(substeps):
                for i in range(n):
                    if resp.identified:
                        pos_r[i, 0], pos_r[i, 1], vel_r[i, 0], vel_r[i, 1] = identified_step(
                            pos_r[i], vel_r[i], v_sp[i], accel[i], resp_r[i], dt, p.accel_max_m_s2, speed_max, resp
                        )
                    else:
                        pos_r[i, 0], pos_r[i, 1], vel_r[i, 0], vel_r[i, 1] = integrate(
                            pos_r[i, 0], pos_r[i, 1], vel_r[i, 0], vel_r[i, 1], accel[i, 0], accel[i, 1], dt, speed_max
                        )
                step += 1
                ts = step * dt
                cx, cy = source_centre(src_r, ts)
                obstacle_centres_into(obs_r, ts, centres)
                observe_sample(ms_r, 0, ts, pos_r, vel_r, cx, cy, centres, radii, scale_r)
                if record:
                    rec_pos[step - first_step] = pos_r
                    rec_vel[step - first_step] = vel_r
                    rec_scale[step - first_step] = scale_r
                    rec_source[step - first_step, 0], rec_source[step - first_step, 1] = cx, cy
                    rec_obstacles[step - first_step] = centres
        pos[r], vel[r], filtered[r], estimate[r], error[r], response[r] = pos_r, vel_r, filt_r, est_r, err_r, resp_r
        scale[r], target[r] = scale_r, target_r
        copy_run(ms_r, 0, ms, r)


@kernel
def identified_step(
    pos: np.ndarray, vel: np.ndarray, v_sp: np.ndarray, u: np.ndarray, state: np.ndarray, dt: float, accel_max: float,
    speed_max: float, resp: ResponseParams,
) -> tuple[float, float, float, float]:
    """One physics step of an agent under PX4's identified response (sim_vehicles' ``_identified_xy``
    and limits): new ``(px, py, vx, vy)``; ``state`` (integral, thrust, last acceleration) is updated."""
    vx, vy = vel[0], vel[1]
    ax, ay, state[0], state[1], state[2], state[3] = respond(
        vx, vy, v_sp[0], v_sp[1], u[0], u[1], state[0], state[1], state[2], state[3], state[4], state[5], dt, resp)
    ax, ay = clip_norm(ax, ay, accel_max)  # MPC_ACC_HOR_MAX, which the bring-up sets to the scenario's
    nvx, nvy = clip_norm(vx + ax * dt, vy + ay * dt, speed_max)
    if nvx != vx + ax * dt or nvy != vy + ay * dt:
        ax, ay = (nvx - vx) / dt, (nvy - vy) / dt
    state[4], state[5] = ax, ay
    return pos[0] + vx * dt + 0.5 * ax * (dt * dt), pos[1] + vy * dt + 0.5 * ay * (dt * dt), vx + ax * dt, vy + ay * dt


class _SensorNoise:
    """Per-run sensor noise: each tick one standard normal per agent from the run's own stream.

    Drawn in blocks of many ticks (numpy's normal stream is the same whether drawn row by row or
    as one block), because a call per run per chunk costs more than the draws themselves.
    """

    def __init__(self, seeds: Sequence[int], agents: int, sigma: float, max_bytes: int = 64 << 20) -> None:
        self.sigma = sigma
        self.agents = agents
        self.streams = [sensor_noise_stream(s) for s in seeds]
        self.block = max(1, min(2000, max_bytes // (8 * len(seeds) * agents)))
        self.buffer = np.zeros((len(seeds), 0, agents))
        self.cursor = 0

    def take(self, ticks: int) -> np.ndarray:
        """(runs, agents, ticks) noise for the next ``ticks`` ticks."""
        if self.sigma == 0.0:
            return np.zeros((len(self.streams), self.agents, ticks))
        parts = []
        while ticks > 0:
            if self.cursor == self.buffer.shape[1]:
                draws = max(self.block, ticks)
                if self.buffer.shape[1] != draws:
                    self.buffer = np.empty((len(self.streams), draws, self.agents))
                for row, g in zip(self.buffer, self.streams, strict=True):
                    g.standard_normal(out=row)  # (ticks, agents): one row per tick, agent 1 first
                self.cursor = 0
            part = self.buffer[:, self.cursor : self.cursor + ticks, :]
            self.cursor += part.shape[1]
            ticks -= part.shape[1]
            parts.append(part)
        return np.ascontiguousarray(self.sigma * np.concatenate(parts, axis=1).transpose(0, 2, 1))


def simulate(
    scenario: Scenario,
    seeds: Sequence[int] | None = None,
    record: bool = False,
    progress: ProgressCallback | None = None,
    threads: int | None = None,
    recorder: Recorder | None = None,
) -> BatchResult:
    """Run the scenario once per seed.

    Parameters
    ----------
    scenario : validated scenario
    seeds : run seeds (sensor noise); default ``[scenario.run.seed]``
    record : keep the physics-rate trajectory in memory and return it (single run only)
    progress : optional callback, about once per simulated second
    threads : how many cores to spread the runs over (default: all numba may use)
    recorder : hand the physics-rate recording to this, one chunk (a simulated second) at a time,
        instead of keeping it (single run only; the result then has no trajectory): memory flat
        in the run's length

    The figures are the same bits whether the run is recorded or not, and however it is.
    """
    seeds = [scenario.run.seed] if seeds is None else list(seeds)
    if (record or recorder is not None) and len(seeds) != 1:
        raise ValueError("recording a run needs exactly one seed")
    if record and recorder is not None:
        raise ValueError("record=True keeps the run in memory; a recorder takes it instead: pass one of them")
    collector = _Collector() if record else None
    sink = collector if collector is not None else recorder
    runs, n = len(seeds), scenario.fleet.agent_count
    params = build.law_params(scenario)
    response = build.vehicle_response(scenario)
    field = build.source_field(scenario)
    obstacles = build.obstacles(scenario)
    index, slot_valid = build.scenario_graph(scenario).neighbour_table()
    offsets = build.formation_offsets(scenario)
    dt = scenario.run.dt_s
    substeps = round(scenario.run.control_period_s / dt)
    total_steps = int(round(scenario.run.duration_s / dt))
    state = FleetState(runs, build.start_positions(scenario))
    metrics = MetricsAccumulator(runs, n, obstacles.names, offsets, scenario.run.capture_radius_m, scenario.run.stop_at_capture)
    noise = _SensorNoise(seeds, n, scenario.source.sensor_noise)
    ticks_per_chunk = max(1, round(1.0 / scenario.run.control_period_s))
    chunk_steps = ticks_per_chunk * substeps
    shape = (chunk_steps + 1, n, 2) if sink is not None else (0, n, 2)
    rec_pos, rec_vel, rec_scale = np.zeros(shape), np.zeros(shape), np.ones(shape[0])
    rec_source, rec_obstacles = np.zeros((shape[0], 2)), np.zeros((shape[0], obstacles.count, 2))
    tick_shape = (ticks_per_chunk if sink is not None else 0, n, 2)
    rec_accel, rec_vsp = np.zeros(tick_shape), np.zeros(tick_shape)
    centre0, obstacles0 = field.centre(0.0), obstacles.centres(0.0)
    if sink is not None:
        rec_pos[0], rec_vel[0], rec_source[0], rec_obstacles[0] = state.pos[0], state.vel[0], centre0, obstacles0
    for r in range(runs):
        observe_sample(metrics.state, r, 0.0, state.pos[r], state.vel[r], centre0[0], centre0[1], obstacles0, obstacles.radii_m, 1.0)
    previous_threads = numba.get_num_threads() if COMPILED else 1
    if COMPILED:
        numba.set_num_threads(min(threads or previous_threads, runs, numba.config.NUMBA_NUM_THREADS))
    step = 0
    while step < total_steps and not metrics.all_done:
        _run_chunk(
            step, ticks_per_chunk, substeps, dt, total_steps, field.params, obstacles.params, params,
            build.sensing_range_m(scenario), scenario.source.range_beacon, scenario.fleet.limits.speed_max_m_s,
            response, index, slot_valid, offsets, state.pos, state.vel, state.filtered, state.estimate, state.error,
            state.scale, state.target, state.response, noise.take(ticks_per_chunk), metrics.state,
            rec_pos, rec_vel, rec_scale, rec_source, rec_obstacles, rec_accel, rec_vsp,
        )
        if sink is not None:
            _hand_over(sink, step, chunk_steps, dt, substeps, metrics, rec_pos, rec_vel, rec_scale, rec_source,
                       rec_obstacles, rec_accel, rec_vsp)
        step = min(step + chunk_steps, total_steps)
        if progress is not None:
            progress(step * dt, int(metrics.state.active.sum()))
    if COMPILED:
        numba.set_num_threads(previous_threads)
    figures = [metrics.figures(r) for r in range(runs)]
    trajectory = ticks = None
    if collector is not None:
        trajectory, ticks = collector.joined()
    return BatchResult(seeds, figures, trajectory, ticks)


def _hand_over(
    sink: Recorder, step: int, chunk_steps: int, dt: float, substeps: int, metrics: MetricsAccumulator,
    rec_pos: np.ndarray, rec_vel: np.ndarray, rec_scale: np.ndarray, rec_source: np.ndarray, rec_obstacles: np.ndarray,
    rec_accel: np.ndarray, rec_vsp: np.ndarray,
) -> None:
    """Give the chunk the kernel just ran from ``step`` (row 0) to the recorder, cut at the run's
    last observed sample (the figures' end: a capture inside the chunk), and carry its last state
    over to row 0 of the next chunk."""
    end = min(step + chunk_steps, int(round(float(metrics.state.last_t_s[0]) / dt)))
    first = 0 if step == 0 else 1  # row 0 of a later chunk was the previous chunk's last sample
    rows = slice(first, end - step + 1)
    first_tick = step // substeps
    flown = -(-end // substeps) - first_tick  # the ticks whose setpoints flew before the end
    at = np.arange(flown) * substeps
    chunk = RecordedChunk(
        trajectory=Trajectory(np.arange(step + first, end + 1) * dt, rec_pos[rows].copy(), rec_vel[rows].copy(),
                              rec_scale[rows].copy(), rec_source[rows].copy(), rec_obstacles[rows].copy()),
        first_tick=first_tick,
        ticks=TickRecord(rec_accel[:flown].copy(), rec_vsp[:flown].copy()),
        tick_positions_m=rec_pos[at].copy(), tick_velocities_m_s=rec_vel[at].copy(), tick_scale=rec_scale[at + 1].copy(),
    )
    last = end - step
    rec_pos[0], rec_vel[0], rec_scale[0] = rec_pos[last], rec_vel[last], rec_scale[last]
    rec_source[0], rec_obstacles[0] = rec_source[last], rec_obstacles[last]
    sink.record(chunk)
