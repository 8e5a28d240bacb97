"""A run folder written as the run goes: trajectory.csv, trajectory_wide.csv and run.mcap streamed
to disk, the plots drawn from a bounded, evenly thinned copy of the trajectory.

:class:`RunRecorder` takes a run in blocks of samples and of control ticks, in time order: the
simulator's chunks (it is a :class:`mass_fleet.sim.simulator.Recorder`) or a fleet run's
trajectory read from its truth log. Each block is cut to the record rate, appended to the CSVs,
its run.mcap messages spooled (report/mcap_log.py) and its samples thinned for the plots, then
dropped: memory does not grow with the run. :meth:`RunRecorder.finish` writes result.json and
run.mcap, and draws the plots.

The record rate (``sim --record-rate HZ``) keeps the first physics sample of every record period,
and the run's last sample; the control ticks in run.mcap are kept the same way (the first of every
record period), but a tick's gap warnings are judged on every tick. The default, the physics rate,
keeps every sample: the files are those of a run written at once, byte for byte.
"""

from __future__ import annotations

import math
from pathlib import Path
from types import TracebackType
from typing import IO, Any

import numpy as np

from mass_fleet.agent.tick_log import AgentTicks
from mass_fleet.config import build
from mass_fleet.config.models import Scenario
from mass_fleet.errors import MassFleetError
from mass_fleet.report.flight_log import FlightLog, TickGaps, formation_errors, run_events
from mass_fleet.report.mcap_log import PATH_EVERY_S, PATH_POINTS, STATE_RATE_HZ, McapSpool, mcap_available
from mass_fleet.report.results import TRAJECTORY_HEADER, write_result, write_trajectory_rows
from mass_fleet.report.thinning import EvenThinning, RateThinning, take
from mass_fleet.report.wide_csv import wide_header, write_wide_rows
from mass_fleet.sim.simulator import RecordedChunk, Trajectory

PLOT_SAMPLES = 10_000
"""The plots (and ``mass-fleet plot``) draw at most this many samples of a run, evenly thinned."""
BLOCK_SAMPLES = 2_000
"""A trajectory handed over whole is recorded this many samples at a time."""


class RecordRateError(MassFleetError):
    """A ``--record-rate`` that is not a rate the run can record at."""


def record_rate_hz(value: str | float | None, dt_s: float) -> float:
    """The record rate ``value`` (Hz; None: the physics rate ``1 / dt_s``) checked: positive, finite
    and not above the physics rate. Raises :class:`RecordRateError` with a one-line reason."""
    physics_hz = 1.0 / dt_s
    if value is None:
        return physics_hz
    try:
        rate = float(value)
    except ValueError:
        raise RecordRateError(f"--record-rate {value}: not a number of Hz") from None
    if not math.isfinite(rate) or rate <= 0:
        raise RecordRateError(f"--record-rate {value}: must be a positive number of Hz")
    if rate > physics_hz * (1 + 1e-9):
        raise RecordRateError(f"--record-rate {value}: above the physics rate, {physics_hz:g} Hz "
                              f"(run.dt_s = {dt_s:g}); at most {physics_hz:g}")
    return rate


class RunRecorder:
    """The streaming writer of one run's folder (see the module docstring).

    Parameters
    ----------
    scenario : the run's scenario
    out_dir : the run folder (made if missing); the CSVs are opened at once
    record_rate : samples per second to record (default: the physics rate, every sample)
    mcap : write run.mcap (if its library is installed)
    plots : keep the thinned trajectory for the plots
    """

    def __init__(self, scenario: Scenario, out_dir: Path, record_rate: float | None = None, mcap: bool = True,
                 plots: bool = True) -> None:
        out_dir.mkdir(parents=True, exist_ok=True)
        self.scenario, self.out_dir = scenario, out_dir
        physics_hz = 1.0 / scenario.run.dt_s
        self.record_rate_hz = physics_hz if record_rate is None else record_rate
        every_sample = record_rate is None or record_rate >= physics_hz * (1 - 1e-9)
        self._offsets = build.formation_offsets(scenario)
        self._graph = build.scenario_graph(scenario)
        self._samples = RateThinning(None if every_sample else 1.0 / self.record_rate_hz)
        self._tick_period_s = None if every_sample else 1.0 / self.record_rate_hz
        self._tick_rate: dict[int, RateThinning] = {}
        self._states = RateThinning(1.0 / STATE_RATE_HZ)
        self._path_rate = RateThinning(PATH_EVERY_S)
        self._path = EvenThinning(PATH_POINTS)
        self._plot = EvenThinning(PLOT_SAMPLES) if plots else None
        self._gaps: dict[int, TickGaps] = {}
        self._dropped: Trajectory | None = None
        """The last sample, when the record rate dropped it (recorded at the end)."""
        self._last: Trajectory | None = None
        """The last recorded sample, for run.mcap's channels and /paths, and its formation errors."""
        self._last_errors: tuple[np.ndarray, np.ndarray] = (np.zeros((0, scenario.fleet.agent_count, 2)), np.zeros(0))
        self._files: list[IO[str]] = []
        self._long = self._open("trajectory.csv", TRAJECTORY_HEADER, newline="")
        self._wide = self._open("trajectory_wide.csv", wide_header(scenario.fleet.agent_count,
                                                                   [o.name for o in scenario.obstacles]))
        self.spool = McapSpool(out_dir / "run.mcap") if mcap and mcap_available() else None
        self.samples = 0
        """Samples recorded so far."""

    def _open(self, name: str, header: str, newline: str | None = None) -> IO[str]:
        fh = (self.out_dir / name).open("w", newline=newline, encoding="utf-8")
        fh.write(header)
        self._files.append(fh)
        return fh

    # ------------------------------------------------------------------ input

    def record(self, chunk: RecordedChunk) -> None:
        """One chunk of a simulator run (:class:`mass_fleet.sim.simulator.Recorder`)."""
        self.add_samples(chunk.trajectory)
        k = chunk.ticks.accel_m_s2.shape[0]
        if k == 0 and chunk.first_tick > 0:
            return
        period = self.scenario.run.control_period_s
        number = np.arange(chunk.first_tick, chunk.first_tick + k)
        t_s = np.round(number * period, 9)
        ticks = {}
        for i in range(self.scenario.fleet.agent_count):
            neighbours = [j + 1 for j in self._graph.neighbours[i]]
            ticks[i + 1] = AgentTicks(
                t_s=t_s, tick=number, phase=["run"] * k, pos_m=chunk.tick_positions_m[:, i],
                vel_m_s=chunk.tick_velocities_m_s[:, i], accel_m_s2=chunk.ticks.accel_m_s2[:, i],
                velocity_setpoints_m_s=chunk.ticks.velocity_setpoints_m_s[:, i], scale=chunk.tick_scale,
                neighbours_used=np.full(k, len(neighbours)), neighbour_ages_s={j: np.zeros(k) for j in neighbours},
            )
        self.add_ticks(ticks)

    def add_trajectory(self, trajectory: Trajectory) -> None:
        """A whole trajectory, recorded a block at a time."""
        for first in range(0, len(trajectory.t_s), BLOCK_SAMPLES):
            self.add_samples(take(trajectory, slice(first, first + BLOCK_SAMPLES)))

    def add_samples(self, block: Trajectory) -> None:
        """The run's next physics samples."""
        n = len(block.t_s)
        if n == 0:
            return
        keep = self._samples.keep(block.t_s)
        self._dropped = None if self._samples.last_kept else take(block, slice(n - 1, n))
        if len(keep):
            self._write(block if len(keep) == n else take(block, keep))

    def add_ticks(self, ticks: dict[int, AgentTicks]) -> None:
        """Every agent's next control ticks (in time order; the same times for every agent, or all
        of an agent's ticks at once)."""
        period = self.scenario.run.control_period_s
        for i, t in ticks.items():
            self._gaps.setdefault(i, TickGaps(period)).feed(t.t_s)
        if self.spool is None:
            return
        if self._tick_period_s is not None:
            ticks = {i: _take_ticks(t, self._tick_rate.setdefault(i, RateThinning(self._tick_period_s)).keep(t.t_s))
                     for i, t in ticks.items()}
        self.spool.add_ticks(ticks)

    def _write(self, block: Trajectory) -> None:
        errors, rms = formation_errors(block, self._offsets)
        record = FlightLog(self.scenario, {}, block, errors, rms, {}, [])
        write_trajectory_rows(self._long, block)
        write_wide_rows(self._wide, record)
        n = len(block.t_s)
        if self.spool is not None:
            self.spool.add_states(record, self._states.keep(block.t_s))
        path = self._path_rate.keep(block.t_s)
        if len(path):
            self._path.feed(take(block, path))
        if self._plot is not None:
            self._plot.feed(block)
        self._last = take(block, slice(n - 1, n))
        self._last_errors = (errors[-1:], rms[-1:])
        self.samples += n

    # ------------------------------------------------------------------ output

    def finish(self, document: dict[str, Any], animate: bool = False, seeking_time_s: float | None = None) -> list[Path]:
        """Write result.json (``document``), close the CSVs, write run.mcap and the plots; returns
        the paths written, as :func:`mass_fleet.report.run_output.write_run_outputs` lists them."""
        if self._dropped is not None:  # the run's end is always recorded
            self._write(self._dropped)
            self._dropped = None
        for fh in self._files:
            fh.close()
        result = self.out_dir / "result.json"
        write_result(result, document)
        written = [result, self.out_dir / "trajectory.csv", self.out_dir / "trajectory_wide.csv"]
        if self.spool is not None and self._last is not None:
            if not self._states.last_kept:  # run.mcap's channels end on the run's last sample
                errors, rms = self._last_errors
                self.spool.add_states(FlightLog(self.scenario, {}, self._last, errors, rms, {}, []), np.array([0]))
            if not self._path_rate.last_kept:
                self._path.feed(self._last)
            paths = self._path.result()
            assert paths is not None
            events = run_events(document, self._gaps, self.scenario.run.control_period_s)
            written.append(self.spool.finish(self.scenario, document, paths.positions_m, events))
            self.spool = None
        if self._plot is not None and (trajectory := self._plot.result()) is not None:
            from mass_fleet.report.plots import write_run_plots

            written += write_run_plots(self.scenario, trajectory, self.out_dir, animate=animate,
                                       seeking_time_s=seeking_time_s)
        return written

    def close(self) -> None:
        """Close what is open (after :meth:`finish`, or instead of it when the run failed)."""
        for fh in self._files:
            fh.close()
        if self.spool is not None:
            self.spool.close()
            self.spool = None

    def __enter__(self) -> RunRecorder:
        return self

    def __exit__(self, kind: type[BaseException] | None, value: BaseException | None, tb: TracebackType | None) -> None:
        self.close()


def _take_ticks(t: AgentTicks, keep: np.ndarray) -> AgentTicks:
    return AgentTicks(t.t_s[keep], t.tick[keep], [t.phase[k] for k in keep], t.pos_m[keep], t.vel_m_s[keep],
                      t.accel_m_s2[keep], t.velocity_setpoints_m_s[keep], t.scale[keep], t.neighbours_used[keep],
                      {j: a[keep] for j, a in t.neighbour_ages_s.items()})
