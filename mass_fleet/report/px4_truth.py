"""A PX4 SIH fleet run judged on SIH's ground truth beside its EKF estimate (issue 12).

A run on ``--vehicles px4-sitl`` is judged on what the companions reported (``states.csv``: PX4's
EKF2 estimate, LOCAL_POSITION_NED). PX4 SITL also logs SIH's truth: each SITL's ulog
(``sitl/agent-<i>/log/*/*.ulg``, written from arming to disarming) holds
``vehicle_local_position`` (the EKF, what LOCAL_POSITION_NED carries; ~125 Hz) and
``vehicle_local_position_groundtruth`` (SIH's state, 50 Hz). This module

1. reads both from each agent's ulog (:func:`read_ulog`, pyulog: the ``report`` extra);
2. maps PX4's clock onto the run's flight time (:func:`clock_offset_s`): the offset that puts the
   ulog's EKF position where ``states.csv`` saw it, fitted per vehicle (the ulog's boot time in
   UTC against world.json's release wall time only checks it);
3. re-judges the run with the very code ``result.json`` came from (``report/fleet_result.py``'s
   :func:`fleet_trajectory` and :func:`fleet_figures`, i.e. ``core/metrics.py``'s capture rule) on
   the same ticks, once on the ulog's EKF and once on the truth, both interpolated to each tick's
   PX4 time;
4. gives EKF-minus-truth position and velocity error statistics over the flight.

The truth is placed in the fleet frame as the companion places the EKF: spawn + local position,
with the EKF's and SIH's local origins set apart by their reference lat/lon. What is left out is
where SIH's own origin lies against the spawn (SIH keeps its home in float32, up to 0.2 m off): the
same in every run, and nothing the estimator does. ``python -m mass_fleet.report.px4_truth_report
RUN...`` prints the tables and draws the plot (report/px4_truth_report.py).
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from mass_fleet.config import build
from mass_fleet.config.loader import load_scenario
from mass_fleet.config.models import Scenario
from mass_fleet.core.metrics import RunFigures
from mass_fleet.errors import MassFleetError
from mass_fleet.extras import require
from mass_fleet.report.fleet_result import fleet_figures, fleet_trajectory, read_states_log
from mass_fleet.sim.simulator import Trajectory

EARTH_RADIUS_M = 6_378_137.0
"""WGS-84's, as launch/sitl.py offsets each SITL's home (report/ must not import launch/: it imports report/)."""
ESTIMATE = "vehicle_local_position"
TRUTH = "vehicle_local_position_groundtruth"
COARSE_STEP_S = 0.02
FINE_STEP_S = 0.0005
"""The clock offset is searched on this grid, then this one within one coarse step."""
APPROACH_S = 3.0
"""Agent 1's approach: this long before the reported capture."""
AFTER_END_S = 3.0
"""How much of the ulog past the run's end a truth that had not reached the source is judged on."""


class TruthError(MassFleetError):
    pass


@dataclass(frozen=True)
class Series:
    """One local NED track: ``t_s (T,)`` on PX4's clock, ``pos_m`` and ``vel_m_s`` ``(T, 2)`` (north, east)."""

    t_s: np.ndarray
    pos_m: np.ndarray
    vel_m_s: np.ndarray

    def at(self, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Position and velocity linearly interpolated at ``t_s`` (which must lie within the track)."""
        if len(t_s) and (t_s.min() < self.t_s[0] - 1e-9 or t_s.max() > self.t_s[-1] + 1e-9):
            raise TruthError(f"the ulog covers {self.t_s[0]:.2f}-{self.t_s[-1]:.2f} s of PX4 time, "
                             f"not {t_s.min():.2f}-{t_s.max():.2f} s")

        def lerp(v: np.ndarray) -> np.ndarray:
            return np.stack([np.interp(t_s, self.t_s, v[:, k]) for k in range(2)], axis=-1)
        return lerp(self.pos_m), lerp(self.vel_m_s)


@dataclass(frozen=True)
class VehicleLog:
    """What one PX4's ulog says: its EKF estimate and SIH's truth, each with its origin."""

    estimate: Series
    truth: Series
    estimate_origin_deg: tuple[float, float]
    """(lat, lon) of the EKF's local origin (its last valid reference)."""
    truth_origin_deg: tuple[float, float]
    boot_utc_s: float | None = None
    """The ulog's ``boot_time_utc_us`` (None where PX4 did not record it)."""

    def truth_in_estimate_frame(self) -> Series:
        """The truth in the EKF's local frame: shifted by where SIH's origin lies from the EKF's."""
        shift = np.array(local_offset_m(self.estimate_origin_deg, self.truth_origin_deg))
        return replace(self.truth, pos_m=self.truth.pos_m + shift)


def local_offset_m(origin_deg: tuple[float, float], point_deg: tuple[float, float]) -> tuple[float, float]:
    """(north, east) of ``point_deg`` from ``origin_deg`` (flat earth, as launch/sitl.py places homes)."""
    lat0, lon0 = origin_deg
    north = math.radians(point_deg[0] - lat0) * EARTH_RADIUS_M
    east = math.radians(point_deg[1] - lon0) * EARTH_RADIUS_M * math.cos(math.radians(lat0))
    return north, east


def _series(data: dict[str, np.ndarray], time_key: str) -> Series:
    t = data[time_key].astype(float) / 1e6
    keep = np.concatenate([[True], np.diff(t) > 0])  # a repeated stamp would break the interpolation
    return Series(t[keep], np.stack([data["x"], data["y"]], axis=-1)[keep].astype(float),
                  np.stack([data["vx"], data["vy"]], axis=-1)[keep].astype(float))


def _origin(data: dict[str, np.ndarray], path: Path, topic: str) -> tuple[float, float]:
    valid = np.flatnonzero(np.isfinite(data["ref_lat"]) & np.isfinite(data["ref_lon"]) & (data["xy_global"] > 0))
    if len(valid) == 0:
        raise TruthError(f"{path}: {topic} never had a global reference")
    k = valid[-1]
    return float(data["ref_lat"][k]), float(data["ref_lon"][k])


def read_ulog(path: Path) -> VehicleLog:
    """The EKF estimate and SIH's truth in one PX4 ulog (needs pyulog, the report extra).

    The estimate is stamped with its ``timestamp_sample`` (the instant it describes), the truth
    with its ``timestamp``.
    """
    require("report", "PX4 ulog readers", ("pyulog",))
    from pyulog import ULog

    try:
        ulog = ULog(str(path), message_name_filter_list=[ESTIMATE, TRUTH])
    except Exception as exc:  # pyulog raises whatever its parser hit on a torn file
        raise TruthError(f"cannot read the ulog {path}: {exc}") from None
    topics = {d.name: d.data for d in ulog.data_list if d.multi_id == 0}
    missing = [t for t in (ESTIMATE, TRUTH) if t not in topics]
    if missing:
        raise TruthError(f"{path} logs no {' and no '.join(missing)} (PX4 SITL logs both by default)")
    boot = ulog.msg_info_dict.get("boot_time_utc_us")
    return VehicleLog(
        estimate=_series(topics[ESTIMATE], "timestamp_sample"),
        truth=_series(topics[TRUTH], "timestamp"),
        estimate_origin_deg=_origin(topics[ESTIMATE], path, ESTIMATE),
        truth_origin_deg=_origin(topics[TRUTH], path, TRUTH),
        boot_utc_s=None if not boot else float(boot) / 1e6,
    )


def clock_offset_s(t_s: np.ndarray, seen_m: np.ndarray, estimate: Series, spawn_m: np.ndarray) -> tuple[float, float]:
    """PX4's time at flight time 0, and the rms (m) left: where ``spawn_m`` + the estimate at
    ``t_s`` + offset best matches the fleet-frame positions ``seen_m`` ``(T, 2)`` the world logged.

    A least-squares search over every offset that keeps the flight inside the track, on a
    COARSE_STEP_S grid, then FINE_STEP_S around the best.
    """
    lo, hi = estimate.t_s[0] - t_s[0], estimate.t_s[-1] - t_s[-1]
    if hi < lo:
        raise TruthError(f"the ulog's track ({estimate.t_s[-1] - estimate.t_s[0]:.1f} s) is shorter than the flight "
                         f"({t_s[-1] - t_s[0]:.1f} s)")

    def cost(offset: float) -> float:
        pos, _ = estimate.at(t_s + offset)
        return float(np.mean(np.sum((spawn_m + pos - seen_m) ** 2, axis=-1)))

    coarse = np.arange(lo, hi + 1e-12, COARSE_STEP_S)
    best = float(coarse[np.argmin([cost(c) for c in coarse])])
    fine = np.arange(max(lo, best - COARSE_STEP_S), min(hi, best + COARSE_STEP_S) + 1e-12, FINE_STEP_S)
    costs = [cost(c) for c in fine]
    k = int(np.argmin(costs))
    return float(fine[k]), math.sqrt(costs[k])


@dataclass(frozen=True)
class ErrorStats:
    """EKF minus truth over the flight, fleet frame (north, east)."""

    pos_mean_m: tuple[float, float]
    pos_std_m: tuple[float, float]
    pos_rms_m: float
    """rms of the horizontal error's length."""
    pos_max_m: float
    vel_rms_m_s: float
    vel_max_m_s: float


def error_stats(estimate: Series, truth: Series, t0_s: float, t1_s: float) -> ErrorStats:
    """EKF-minus-truth statistics over PX4 time ``t0_s..t1_s``, at the estimate's own samples."""
    inside = (estimate.t_s >= t0_s) & (estimate.t_s <= t1_s)
    if not inside.any():
        raise TruthError(f"no estimate between {t0_s:.2f} and {t1_s:.2f} s of PX4 time")
    pos, vel = truth.at(estimate.t_s[inside])
    dp, dv = estimate.pos_m[inside] - pos, estimate.vel_m_s[inside] - vel
    ep, ev = np.hypot(dp[:, 0], dp[:, 1]), np.hypot(dv[:, 0], dv[:, 1])
    return ErrorStats(
        pos_mean_m=(float(dp[:, 0].mean()), float(dp[:, 1].mean())),
        pos_std_m=(float(dp[:, 0].std()), float(dp[:, 1].std())),
        pos_rms_m=float(np.sqrt(np.mean(ep ** 2))), pos_max_m=float(ep.max()),
        vel_rms_m_s=float(np.sqrt(np.mean(ev ** 2))), vel_max_m_s=float(ev.max()),
    )


def rejudged(scenario: Scenario, judged: Trajectory, offsets_s: Sequence[float], tracks: Sequence[Series],
             spawn_m: np.ndarray) -> tuple[RunFigures, Trajectory]:
    """The run's figures with agent i at ``spawn_m[i]`` + ``tracks[i]`` at each tick's PX4 time
    (``judged.t_s + offsets_s[i]``), everything else (ticks, scale, source, obstacles) as judged."""
    pos = np.empty_like(judged.positions_m)
    vel = np.empty_like(judged.velocities_m_s)
    for i, (offset, track) in enumerate(zip(offsets_s, tracks, strict=True)):
        p, v = track.at(judged.t_s + offset)
        pos[:, i], vel[:, i] = spawn_m[i] + p, v
    trajectory = replace(judged, positions_m=pos, velocities_m_s=vel)
    return fleet_figures(scenario, trajectory), trajectory


@dataclass(frozen=True)
class RunComparison:
    """One run judged three ways, and its estimator's errors."""

    run: Path
    reported: RunFigures
    """From ``states.csv``, as ``result.json`` (the companions' telemetry)."""
    estimate: RunFigures
    """From the ulogs' EKF at each tick."""
    truth: RunFigures
    """From the ulogs' SIH truth at each tick."""
    offsets_s: list[float]
    fit_rms_m: list[float]
    """How far ``states.csv`` is from the ulog's EKF once aligned, per agent (telemetry rate and propagation)."""
    boot_check_s: list[float | None]
    """Fitted offset minus the one the ulog's UTC boot time and world.json's release wall time give."""
    errors: list[ErrorStats]
    leader_truth_distance_at_capture_m: float | None
    """Where SIH had agent 1 (from the source) when the reported position entered the capture radius."""
    truth_after_end: RunFigures | None = None
    """Where the truth did not reach the source by the run's end: judged on AFTER_END_S more of the
    ulog, past the end (the law no longer flying: the companions hold)."""
    approach: Approach | None = None
    timing: CompanionTiming | None = None
    tracking_rms_m: list[float] | None = None
    """Each vehicle's rms distance from its reference (result.json's ``reference_tracking``)."""
    tracks: tuple[Trajectory, Trajectory] | None = field(default=None, repr=False, compare=False)
    """The re-judged trajectories, on the ulog's EKF and on SIH's truth (past the end where judged so)."""


@dataclass(frozen=True)
class Approach:
    """Agent 1 over the APPROACH_S before the reported capture: mean speed towards the source."""

    ekf_velocity_m_s: float
    """By the EKF's velocity (what PX4's velocity loop holds)."""
    ekf_position_rate_m_s: float
    """By the rate of the EKF's position (what the law and the capture see)."""
    truth_m_s: float


def approach(estimate: Trajectory, truth: Trajectory, capture_s: float) -> Approach:
    """Agent 1's :class:`Approach` on the two re-judged trajectories."""
    def towards(traj: Trajectory) -> tuple[float, float]:
        k = (traj.t_s >= capture_s - APPROACH_S - 1e-9) & (traj.t_s <= capture_s + 1e-9)
        t = traj.t_s[k]
        off = traj.source_centres_m[k] - traj.positions_m[k, 0]
        unit = off / np.hypot(off[:, :1], off[:, 1:])
        along = float(np.mean(np.sum(traj.velocities_m_s[k, 0] * unit, axis=-1)))
        dist = np.hypot(off[:, 0], off[:, 1])
        return along, float((dist[0] - dist[-1]) / (t[-1] - t[0]))
    ekf_v, ekf_rate = towards(estimate)
    truth_v, _ = towards(truth)
    return Approach(ekf_v, ekf_rate, truth_v)


@dataclass(frozen=True)
class CompanionTiming:
    """The companions' control ticks while the law flew (their tick logs), the worst of the fleet."""

    p99_interval_ms: float
    max_interval_ms: float
    late_ticks: int
    """Intervals longer than 1.5 control periods, over all companions."""
    worst_neighbour_age_s: float | None
    """SCENARIOS.md's tau: the oldest neighbour sample a law used, as each companion's log says it
    (None where none says it)."""


WORST_AGE = re.compile(r"worst neighbour age ([\d.]+) s")


def companion_timing(run_dir: Path, agents: int, period_s: float, end_s: float) -> CompanionTiming | None:
    """From ``logs/agent-<i>.ticks.csv`` and ``logs/agent-<i>.log`` (None if a companion kept no tick log)."""
    from mass_fleet.agent.tick_log import TickLogError, read_tick_log

    p99, worst, late = [], 0.0, 0
    for i in range(1, agents + 1):
        try:
            ticks = read_tick_log(run_dir / "logs" / f"agent-{i}.ticks.csv").until(end_s)
        except TickLogError:
            return None
        gaps = np.diff(ticks.t_s[np.array([p == "run" for p in ticks.phase], dtype=bool)])
        if len(gaps) == 0:
            return None
        p99.append(float(np.percentile(gaps, 99)))
        worst, late = max(worst, float(gaps.max())), late + int(np.sum(gaps > 1.5 * period_s))
    ages = [float(m) for log in sorted((run_dir / "logs").glob("agent-*.log"))
            for m in WORST_AGE.findall(log.read_text(errors="replace"))]
    return CompanionTiming(1e3 * max(p99), 1e3 * worst, late, max(ages) if ages else None)


def agent_ulog(run_dir: Path, agent: int) -> Path:
    """Agent ``agent``'s ulog: the newest one its SITL wrote (one per arming)."""
    logs = sorted((run_dir / "sitl" / f"agent-{agent}" / "log").glob("*/*.ulg"))
    if not logs:
        raise TruthError(f"{run_dir}: agent {agent}'s SITL wrote no ulog (sitl/agent-{agent}/log/*/*.ulg)")
    return logs[-1]


def compare_logs(scenario: Scenario, run_dir: Path, logs: Sequence[VehicleLog]) -> RunComparison:
    """Judge the run in ``run_dir`` (world.json, states.csv) on ``logs`` (one per agent, agent 1 first)."""
    if (run_dir / "truth.csv").exists():
        raise TruthError(f"{run_dir} was judged on the stubs' truth log, not on telemetry: nothing to compare")
    try:
        world = json.loads((run_dir / "world.json").read_text())
    except (OSError, ValueError) as exc:
        raise TruthError(f"no usable world.json in {run_dir}: {exc}") from None
    n = scenario.fleet.agent_count
    if len(logs) != n:
        raise TruthError(f"{len(logs)} ulogs for {n} agents")
    spawn = build.vehicle_origins(scenario)
    judged = fleet_trajectory(scenario, run_dir / "truth.csv", world, spawn)
    reported = fleet_figures(scenario, judged)
    t_seen, seen, _ = read_states_log(run_dir / "states.csv", n)
    flight = (t_seen >= 0.0) & (t_seen <= judged.t_s[-1] + 1e-9)
    offsets, fits, checks = [], [], []
    for i, log in enumerate(logs):
        offset, rms = clock_offset_s(t_seen[flight], seen[flight, i], log.estimate, spawn[i])
        offsets.append(offset)
        fits.append(rms)
        release_wall = world.get("release_wall_time_s")
        checks.append(None if log.boot_utc_s is None or release_wall is None
                      else offset - (float(release_wall) - log.boot_utc_s))
    truths = [log.truth_in_estimate_frame() for log in logs]
    estimate, estimate_traj = rejudged(scenario, judged, offsets, [log.estimate for log in logs], spawn)
    truth, truth_traj = rejudged(scenario, judged, offsets, truths, spawn)
    errors = [error_stats(log.estimate, tr, off, off + judged.t_s[-1]) for log, tr, off in zip(logs, truths, offsets, strict=True)]
    after = None
    if truth.seeking_time_s is None:
        longer = extended(scenario, judged, min(AFTER_END_S, min(log.truth.t_s[-1] - off - judged.t_s[-1]
                                                                   for log, off in zip(logs, offsets, strict=True))))
        after, truth_traj = rejudged(scenario, longer, offsets, truths, spawn)
    at_capture, near = None, None
    if reported.seeking_time_s is not None:
        k = int(np.argmin(np.abs(judged.t_s - reported.seeking_time_s)))
        at_capture = float(np.hypot(*(truth_traj.positions_m[k, 0] - truth_traj.source_centres_m[k])))
        near = approach(estimate_traj, truth_traj, reported.seeking_time_s)
    timing = companion_timing(run_dir, n, 1.0 / scenario.run.control_rate_hz, judged.t_s[-1])
    return RunComparison(run_dir, reported, estimate, truth, offsets, fits, checks, errors, at_capture, after, near,
                         timing, _tracking(run_dir, n), (estimate_traj, truth_traj))


def _tracking(run_dir: Path, agents: int) -> list[float] | None:
    try:
        forms = json.loads((run_dir / "result.json").read_text())["vehicles"]["setpoint_forms"]
        return [float(forms[str(i)]["reference_tracking"]["rms_m"]) for i in range(1, agents + 1)]
    except (OSError, ValueError, KeyError, TypeError):
        return None


def extended(scenario: Scenario, judged: Trajectory, extra_s: float) -> Trajectory:
    """``judged`` with ``extra_s`` more ticks at its own period, the last scale held (positions
    and velocities of the new ticks are left as the last ones: :func:`rejudged` fills them in)."""
    period = float(np.median(np.diff(judged.t_s)))
    more = judged.t_s[-1] + period * np.arange(1, int(extra_s / period) + 1)
    field, obstacles = build.source_field(scenario), build.obstacles(scenario)

    def held(a: np.ndarray) -> np.ndarray:
        return np.concatenate([a, np.repeat(a[-1:], len(more), axis=0)])
    return Trajectory(
        t_s=np.concatenate([judged.t_s, np.round(more, 6)]), positions_m=held(judged.positions_m),
        velocities_m_s=held(judged.velocities_m_s), scale=held(judged.scale),
        source_centres_m=np.concatenate([judged.source_centres_m, np.array([field.centre(x) for x in more]).reshape(-1, 2)]),
        obstacle_centres_m=np.concatenate([judged.obstacle_centres_m,
                                           np.array([obstacles.centres(x) for x in more]).reshape(len(more), -1, 2)]),
    )


def run_scenario(run_dir: Path, stop_at_capture: bool = False) -> Scenario:
    """The scenario as run.json says it flew; ``stop_at_capture``: as if it had stopped at capture
    (for a run flown on past it with ``run.stop_at_capture=false``: each judgement then ends at its
    own capture, the flight before it being the same)."""
    try:
        run = json.loads((run_dir / "run.json").read_text())
    except (OSError, ValueError) as exc:
        raise TruthError(f"no usable run.json in {run_dir}: {exc}") from None
    return load_scenario(run["scenario"], [*run.get("overrides", []), *(["run.stop_at_capture=true"] if stop_at_capture else [])])


def compare_run(run_dir: Path, stop_at_capture: bool = False) -> RunComparison:
    """:func:`compare_logs` on :func:`run_scenario` and on each agent's ulog."""
    scenario = run_scenario(run_dir, stop_at_capture)
    logs = [read_ulog(agent_ulog(run_dir, i)) for i in range(1, scenario.fleet.agent_count + 1)]
    return compare_logs(scenario, run_dir, logs)
