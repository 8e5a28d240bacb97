"""A fleet run's figures, from what actually flew: the vehicles' truth log.

The same :class:`MetricsAccumulator` as the simulator's, fed the vehicle simulator's physics-rate
truth (converted to the fleet frame, from release on), with agent 1's shrink scale as the world
recorded it per tick. So ``mass-fleet up`` and ``mass-fleet sim`` report through one code path.
External vehicles keep no truth log we can read: their runs are measured from the world's
``states.csv`` (the companions' telemetry positions at the control rate), and the result says so.
"""

from __future__ import annotations

import itertools
import json
import math
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from mass_fleet.config import build
from mass_fleet.config.models import Scenario
from mass_fleet.core.metrics import MetricsAccumulator, RunFigures
from mass_fleet.errors import MassFleetError
from mass_fleet.extras import require
from mass_fleet.report.flight_log import fleet_tick_streams
from mass_fleet.report.results import result_document
from mass_fleet.report.run_stream import RunRecorder
from mass_fleet.report.thinning import join, take
from mass_fleet.sim.simulator import Trajectory


class ResultError(MassFleetError):
    pass


CSV_BLOCK_ROWS = 10_000
"""A truth or states log is read this many rows at a time: memory does not grow with the run."""
TICK_WINDOW_S = 10.0
"""The companions' tick logs are read this much run time at a time."""


def _csv_blocks(path: Path, what: str, columns: int) -> Iterator[np.ndarray]:
    """The rows of the CSV at ``path`` (its header skipped) as float arrays of at most
    :data:`CSV_BLOCK_ROWS` rows. A last line cut short (its writer died mid-line) is dropped; any
    other bad line is a :class:`ResultError` naming the file and its lines."""
    try:
        fh = path.open(encoding="utf-8", newline="")
    except OSError as exc:
        raise ResultError(f"cannot read {what} {path}: {exc}") from None
    with fh:
        try:
            fh.readline()
            first_line = 2
            while lines := list(itertools.islice(fh, CSV_BLOCK_ROWS)):
                if not lines[-1].endswith("\n"):
                    lines.pop()  # torn: only the file's last line can lack its newline
                try:
                    block = np.loadtxt(lines, delimiter=",", ndmin=2) if lines else np.zeros((0, columns))
                except ValueError as exc:
                    raise ResultError(f"{path}: lines {first_line}-{first_line + len(lines) - 1}: {exc}") from None
                if block.shape[1] != columns:
                    raise ResultError(f"{path}: lines {first_line}-{first_line + len(lines) - 1}: "
                                      f"{block.shape[1]} columns, expected {columns}")
                first_line += len(lines)
                yield block
        except (OSError, UnicodeDecodeError) as exc:
            raise ResultError(f"cannot read {what} {path}: {exc}") from None


def _whole_samples(data: np.ndarray, agents: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The samples of truth-log rows ``data`` that have a row for every vehicle, in (time, sysid) order."""
    data = data[np.lexsort((data[:, 1], data[:, 0]))]
    _, counts = np.unique(data[:, 0], return_counts=True)
    complete = data[np.repeat(counts == agents, counts)].reshape(-1, agents, 8)
    rows = complete[:, :, 2:]
    return complete[:, 0, 0], rows[:, :, :3], rows[:, :, 3:]


def truth_log_samples(path: Path, agents: int) -> Iterator[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Blocks of ``t_s (T,)``, local NED positions ``(T, N, 3)`` and velocities, one row per
    physics sample, in time order.

    Samples where not every vehicle has a row (the last one after a crash) are dropped.
    """
    what = "the vehicles' truth log"
    carry = np.zeros((0, 8))
    seen = False
    for block in _csv_blocks(path, what, 8):
        seen = seen or len(block) > 0
        data = np.concatenate([carry, block]) if len(carry) else block
        if len(data) and np.any(np.diff(data[:, 0]) < 0):
            raise ResultError(f"{what} {path} goes back in time (its rows must be in time order)")
        cut = int(np.searchsorted(data[:, 0], data[-1, 0], side="left")) if len(data) else 0
        carry = data[cut:]  # the newest time may go on in the next block
        if cut:
            yield _whole_samples(data[:cut], agents)
    if not seen:
        raise ResultError(f"{what} {path} is empty")
    if len(carry):
        yield _whole_samples(carry, agents)


def read_truth_log(path: Path, agents: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The whole of :func:`truth_log_samples` at once."""
    t, pos, vel = zip(*truth_log_samples(path, agents), strict=True)
    return np.concatenate(t), np.concatenate(pos), np.concatenate(vel)


def states_log_samples(path: Path, agents: int) -> Iterator[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Blocks of ``t_s (T,)`` since release, fleet-frame positions ``(T, N, 2)`` and velocities,
    from ``states.csv`` (a tick every ``agents`` rows; a torn last tick is dropped)."""
    carry = np.zeros((0, 7))
    any_tick = False
    for block in _csv_blocks(path, "the world's states log", 7):
        data = np.concatenate([carry, block]) if len(carry) else block
        rows = len(data) // agents * agents
        carry = data[rows:]
        if rows:
            any_tick = True
            ticks = data[:rows].reshape(-1, agents, data.shape[1])
            yield ticks[:, 0, 0], ticks[:, :, 2:4], ticks[:, :, 4:6]
    if not any_tick:
        raise ResultError(f"the world's states log {path} holds no complete tick")


def read_states_log(path: Path, agents: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The whole of :func:`states_log_samples` at once."""
    t, pos, vel = zip(*states_log_samples(path, agents), strict=True)
    return np.concatenate(t), np.concatenate(pos), np.concatenate(vel)


def trajectory_blocks(scenario: Scenario, truth_log: Path, world: dict[str, Any], spawn_m: np.ndarray
                      ) -> Iterator[Trajectory]:
    """The run from release to its end, in the fleet frame, with time since release, a block at a time.

    From the vehicles' truth log if there is one, else from the world's states log beside it.
    """
    release = world.get("release_vehicle_time_s")
    if release is None:
        raise ResultError("the world never released the fleet (no release time in world.json)")
    n = scenario.fleet.agent_count
    from_truth = truth_log.exists()
    if from_truth:
        samples = truth_log_samples(truth_log, n)
    else:
        samples = states_log_samples(truth_log.with_name("states.csv"), n)
        spawn_m = np.zeros_like(spawn_m)  # already in the fleet frame
    if from_truth and world.get("end_vehicle_time_s") is not None:
        end_t = float(world["end_vehicle_time_s"]) - release  # realtime: the vehicles' clock, not the world's
    else:
        end_t = float(world.get("end_t_s", math.inf))
    changes = world.get("scale", [])  # (tick time, agent 1's scale) where it changed (world/conductor.py)
    change_t = np.array([float(c[0]) for c in changes])
    change_scale = np.array([float(c[1]) for c in changes])
    period = float(world["tick_period_s"])
    field, obstacles = build.source_field(scenario), build.obstacles(scenario)
    any_sample = False
    for t, pos, vel in samples:
        if from_truth:
            start = np.searchsorted(t, release - 1e-9)
            t, pos, vel = t[start:] - release, pos[start:], vel[start:]
        stop = int(np.searchsorted(t, end_t + 1e-9))
        ended = stop < len(t)
        t, pos, vel = np.round(t[:stop], 6), pos[:stop], vel[:stop]
        if len(t):
            any_sample = True
            # the scale in force at t: the last change at a tick before t (a tick's setpoint flies after it)
            idx = np.searchsorted(change_t, t - 1e-6 * period, side="left") - 1
            yield Trajectory(
                t_s=t,
                positions_m=spawn_m[None, :, :] + pos[:, :, :2],
                velocities_m_s=vel[:, :, :2],
                scale=np.where(idx >= 0, change_scale[np.maximum(idx, 0)] if len(changes) else 1.0, 1.0),
                source_centres_m=np.array([field.centre(x) for x in t]).reshape(len(t), 2),
                obstacle_centres_m=np.array([obstacles.centres(x) for x in t]).reshape(len(t), -1, 2),
            )
        if ended:
            break
    if not any_sample:
        raise ResultError("the truth log holds no sample after release")


def fleet_trajectory(scenario: Scenario, truth_log: Path, world: dict[str, Any], spawn_m: np.ndarray) -> Trajectory:
    """The whole of :func:`trajectory_blocks` at once."""
    return join(list(trajectory_blocks(scenario, truth_log, world, spawn_m)))


def fleet_figures(scenario: Scenario, trajectory: Trajectory | Iterable[Trajectory]) -> RunFigures:
    """The run's figures (core/metrics.py, as the simulator's) from its trajectory, whole or in blocks."""
    obstacles = build.obstacles(scenario)
    acc = MetricsAccumulator(1, scenario.fleet.agent_count, obstacles.names, build.formation_offsets(scenario),
                             scenario.run.capture_radius_m, scenario.run.stop_at_capture)
    for block in [trajectory] if isinstance(trajectory, Trajectory) else trajectory:
        acc.observe(block.t_s, block.positions_m, block.velocities_m_s, block.source_centres_m,
                    block.obstacle_centres_m, obstacles.radii_m, block.scale)
        if acc.all_done:  # captured, with the run stopping there: later samples change nothing
            break
    return acc.figures()


def _world_document(out_dir: Path) -> dict[str, Any]:
    try:
        return dict(json.loads((out_dir / "world.json").read_text()))
    except (OSError, ValueError) as exc:
        raise ResultError(f"no usable world.json in {out_dir}: {exc}") from None


def _run_figures(scenario: Scenario, out_dir: Path, world: dict[str, Any], spawn_m: np.ndarray) -> RunFigures:
    figures = fleet_figures(scenario, trajectory_blocks(scenario, out_dir / "truth.csv", world, spawn_m))
    figures.extra.update({  # deterministic in lockstep: wall-clock figures go to world.json only
        "measured_from": "vehicle truth" if (out_dir / "truth.csv").exists() else "companion telemetry (states.csv)",
        "ticks": world.get("ticks"),
        "end_reason": world.get("end_reason"),
        "late_setpoints": world.get("late_setpoints", {}),
    })
    return figures


def write_fleet_outputs(scenario: Scenario, out_dir: Path, mode: str, spawn_m: np.ndarray,
                        extra: dict[str, Any] | None = None, plots: bool = True,
                        mcap: bool = True, record_rate: float | None = None) -> tuple[RunFigures, list[Path]]:
    """result.json, trajectory.csv, trajectory_wide.csv, run.mcap and (if ``plots``) the plots of a
    fleet run, beside its logs, at ``record_rate`` samples a second (None: every physics sample).

    The truth log is read twice, a block at a time: once for the figures (where the run ends), then
    to write the trajectory up to that end; the companions' tick logs side by side, a time window
    at a time (run.mcap interleaves them by time). Memory does not grow with the run."""
    world = _world_document(out_dir)
    figures = _run_figures(scenario, out_dir, world, spawn_m)
    document = result_document(scenario, mode, figures, extra)  # type: ignore[arg-type]
    if plots:
        require("report", f"mass-fleet {mode} plots", ("matplotlib", "PIL"))
    end_s = figures.duration_s
    with RunRecorder(scenario, out_dir, record_rate, mcap=mcap, plots=plots) as recorder:
        for block in trajectory_blocks(scenario, out_dir / "truth.csv", world, spawn_m):
            keep = block.t_s <= end_s + 1e-9
            recorder.add_trajectory(block if keep.all() else take(block, keep))
            if not keep.all():
                break
        streams = fleet_tick_streams(out_dir / "logs", scenario.fleet.agent_count)
        window_end = 0.0
        while window_end < end_s:  # every agent's ticks, TICK_WINDOW_S at a time, in time order
            window_end = min(window_end + TICK_WINDOW_S, end_s)
            recorder.add_ticks({i: stream.before(window_end) for i, stream in streams.items()})
        return figures, recorder.finish(document, seeking_time_s=figures.seeking_time_s)
