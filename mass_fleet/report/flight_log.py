"""One run as its logs show it beyond ``result.json``: gathered once for ``trajectory_wide.csv`` and ``run.mcap``.

The trajectory (what flew, physics rate), each agent's formation error on it, each agent's control
ticks (what its law saw and sent) and the run's events (release, contacts, capture, end). The
simulator's ticks come from its recording (ideal bus: every neighbour's sample is this tick's, age
0); a fleet's from the companions' tick logs (agent/tick_log.py), where a run has them.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from mass_fleet.agent.tick_log import AgentTicks, TickLogError, tick_log_blocks
from mass_fleet.config import build
from mass_fleet.config.models import Scenario
from mass_fleet.sim.simulator import BatchResult, Trajectory

log = logging.getLogger("mass_fleet.report")
GAP_TICKS = 5
"""A companion silent for more control periods than this gets a warning event (killed, restarted, starved)."""


@dataclass(frozen=True)
class RunEvent:
    t_s: float
    level: Literal["info", "warning", "error"]
    text: str
    source: str = "run"
    """Who it is about: ``run``, ``agent3``, ..."""


@dataclass
class FlightLog:
    scenario: Scenario
    result: dict[str, Any]
    """The run's result.json document."""
    trajectory: Trajectory
    formation_errors_m: np.ndarray
    """(T, N, 2) ``p_i - p_1 - s (r_Fi - r_F1)``; zero for agent 1."""
    formation_rms_m: np.ndarray
    """(T,) over the followers, as result.json's ``formation_rms_error_m``."""
    ticks: dict[int, AgentTicks]
    """Agent id -> its control ticks (agents without any are absent)."""
    events: list[RunEvent]


def formation_errors(trajectory: Trajectory, offsets_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per agent and sample, its offset from its slot in the (scaled) formation about agent 1, and the RMS over the followers."""
    pos = trajectory.positions_m
    slots = pos[:, :1, :] + trajectory.scale[:, None, None] * (offsets_m - offsets_m[0])[None, :, :]
    errors = pos - slots
    n = pos.shape[1]
    rms = np.sqrt((errors[:, 1:, :] ** 2).sum(axis=(1, 2)) / (n - 1)) if n > 1 else np.zeros(len(pos))
    return errors, rms


def sim_ticks(scenario: Scenario, batch: BatchResult) -> dict[int, AgentTicks]:
    """The simulator's recorded ticks, per agent, with the trajectory's state at each tick."""
    traj, rec = batch.trajectory, batch.ticks
    if traj is None or rec is None:
        return {}
    k = rec.accel_m_s2.shape[0]
    substeps = round(scenario.run.control_period_s / scenario.run.dt_s)
    at = np.arange(k) * substeps
    scale = traj.scale[np.minimum(at + 1, len(traj.t_s) - 1)]  # the scale a tick computes holds over its steps
    graph = build.scenario_graph(scenario)
    out = {}
    for i in range(scenario.fleet.agent_count):
        neighbours = [j + 1 for j in graph.neighbours[i]]
        out[i + 1] = AgentTicks(
            t_s=np.round(np.arange(k) * scenario.run.control_period_s, 9), tick=np.arange(k), phase=["run"] * k,
            pos_m=traj.positions_m[at, i], vel_m_s=traj.velocities_m_s[at, i], accel_m_s2=rec.accel_m_s2[:, i],
            velocity_setpoints_m_s=rec.velocity_setpoints_m_s[:, i], scale=scale,
            neighbours_used=np.full(k, len(neighbours)), neighbour_ages_s={j: np.zeros(k) for j in neighbours},
        )
    return out


class TickStream:
    """One agent's tick log, read forward a time window at a time (:meth:`before`)."""

    def __init__(self, blocks: Iterator[AgentTicks]) -> None:
        self._blocks = blocks
        first = next(blocks)
        self._empty = first.take(np.zeros(len(first.t_s), dtype=bool))
        self._held: AgentTicks | None = first
        self.any = len(first.t_s) > 0
        """The log holds at least one tick."""

    def before(self, t_s: float) -> AgentTicks:
        """The ticks not taken yet that are earlier than ``t_s`` (by ``AgentTicks.until``'s rule)."""
        parts = [self._empty]
        while self._held is not None:
            early = self._held.t_s < t_s - 1e-9
            parts.append(self._held.take(early))
            if not early.all():
                self._held = self._held.take(~early)
                break
            self._held = next(self._blocks, None)
        return AgentTicks.join(parts)


def fleet_tick_streams(log_dir: Path, agents: int) -> dict[int, TickStream]:
    """The companions' tick logs in ``log_dir`` that hold a tick, opened to be read in time order;
    a missing or unreadable one is left out, with a log line."""
    out = {}
    for i in range(1, agents + 1):
        path = log_dir / f"agent-{i}.ticks.csv"
        if not path.exists():
            continue
        try:
            stream = TickStream(tick_log_blocks(path))
        except TickLogError as exc:
            log.warning("%s", exc)
            continue
        if stream.any:
            out[i] = stream
    return out


class TickGaps:
    """Where one agent's control ticks stopped for more than GAP_TICKS periods, found as they go by."""

    def __init__(self, period_s: float) -> None:
        self.period_s = period_s
        self.gaps: list[tuple[float, float]] = []
        """(time of the tick before the gap, time of the one after)."""
        self.last_t_s: float | None = None

    def feed(self, t_s: np.ndarray) -> None:
        """The agent's next tick times (later than those fed before)."""
        if len(t_s) == 0:
            return
        times = np.asarray(t_s, dtype=float) if self.last_t_s is None else np.concatenate([[self.last_t_s], t_s])
        for gap in np.flatnonzero(np.diff(times) > GAP_TICKS * self.period_s):
            self.gaps.append((float(times[gap]), float(times[gap + 1])))
        self.last_t_s = float(times[-1])


def run_events(result: dict[str, Any], ticks: dict[int, AgentTicks] | dict[int, TickGaps], period_s: float) -> list[RunEvent]:
    """What happened when, from the result and the ticks (or their gaps), in time order."""
    end = float(result["duration_s"])
    events = [RunEvent(0.0, "info", f"released: {result['agents']} agents ({result['mode']})")]
    for c in result.get("collisions", []):
        events.append(RunEvent(float(c["t_s"]), "warning", f"agent {c['agent']} touched obstacle {c['obstacle']}",
                               f"agent{c['agent']}"))
    if result.get("first_shrink_t_s") is not None:
        events.append(RunEvent(float(result["first_shrink_t_s"]), "info", "the formation begins to shrink"))
    if result.get("seeking_time_s") is not None:
        events.append(RunEvent(float(result["seeking_time_s"]), "info", "agent 1 reached the source", "agent1"))
    for i, t in sorted(ticks.items()):
        if isinstance(t, AgentTicks):
            watch = TickGaps(period_s)
            watch.feed(t.t_s)
        else:
            watch = t
        if watch.last_t_s is None:  # no tick at all
            continue
        for before, after in watch.gaps:
            events.append(RunEvent(before, "warning", f"agent {i}: no control tick for {after - before:.2f} s", f"agent{i}"))
        if watch.last_t_s < end - GAP_TICKS * period_s:
            events.append(RunEvent(watch.last_t_s, "warning", f"agent {i}: last control tick", f"agent{i}"))
    reason = result.get("end_reason") or ("captured" if result.get("reached") else "duration")
    events.append(RunEvent(end, "info" if result.get("reached") else "warning", f"run ended: {reason}"))
    return sorted(events, key=lambda e: e.t_s)


def flight_log(scenario: Scenario, result: dict[str, Any], trajectory: Trajectory,
               ticks: dict[int, AgentTicks]) -> FlightLog:
    errors, rms = formation_errors(trajectory, build.formation_offsets(scenario))
    return FlightLog(scenario, result, trajectory, errors, rms, ticks,
                     run_events(result, ticks, scenario.run.control_period_s))


def sample_indices(t_s: np.ndarray, period_s: float) -> np.ndarray:
    """The first sample of every ``period_s`` interval, and the last sample: a physics-rate series at a lower rate."""
    if len(t_s) == 0:
        return np.zeros(0, dtype=int)
    bins = np.floor(np.asarray(t_s) / period_s + 1e-6)
    keep = np.concatenate([[True], bins[1:] > bins[:-1]])
    keep[-1] = True
    return np.flatnonzero(keep)
