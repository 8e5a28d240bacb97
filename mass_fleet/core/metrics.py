"""What a run reports (MODEL.md "What a run reports"), accumulated sample by sample.

The in-process simulator feeds it every physics step of every run from its compiled loop; the
fleet feeds it the vehicles' truth log through :meth:`MetricsAccumulator.observe`. Either way the
figures come from :func:`observe_sample`, so the two modes differ only in what actually flew.
Nothing here keeps the trajectory: memory stays flat however long or wide the batch.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from mass_fleet.core.jit import kernel, outlined_kernel


class MetricsState(NamedTuple):
    """Per-run running figures (arrays indexed by run first)."""

    active: np.ndarray
    """(R,) bool: still observing (False once reached when the run stops at capture)."""
    reached: np.ndarray
    seeking_time_s: np.ndarray
    last_t_s: np.ndarray
    leader_min_m: np.ndarray
    """(R, M) agent 1's minimum edge distance per obstacle."""
    fleet_min_m: np.ndarray
    """(R, M) minimum over all agents."""
    closest_agent: np.ndarray
    """(R, M) 0-based agent that came closest."""
    first_contact_s: np.ndarray
    """(R, N, M) first time agent i touched obstacle m (nan: never)."""
    min_pair_m: np.ndarray
    rms_final_m: np.ndarray
    rms_max_m: np.ndarray
    min_scale: np.ndarray
    first_shrink_s: np.ndarray
    max_speed_m_s: np.ndarray
    follower_offsets_m: np.ndarray
    """(N-1, 2) ``r_Fi - r_F1`` for the formation error."""
    capture_radius_m: float
    stop_at_capture: bool


@outlined_kernel
def observe_sample(
    ms: MetricsState,
    run: int,
    t_s: float,
    positions_m: np.ndarray,
    velocities_m_s: np.ndarray,
    cx: float,
    cy: float,
    obstacle_centres_m: np.ndarray,
    obstacle_radii_m: np.ndarray,
    scale: float,
) -> None:
    """Fold one physics-rate sample of run ``run`` (positions/velocities (N, 2)) into ``ms``."""
    if not ms.active[run]:
        return
    n = positions_m.shape[0]
    ms.last_t_s[run] = t_s
    if not ms.reached[run]:
        if math.sqrt((positions_m[0, 0] - cx) ** 2 + (positions_m[0, 1] - cy) ** 2) <= ms.capture_radius_m:
            ms.reached[run] = True
            ms.seeking_time_s[run] = t_s
            if ms.stop_at_capture:
                ms.active[run] = False  # this sample still counts
    for m in range(obstacle_radii_m.shape[0]):
        for i in range(n):
            edge = (
                math.sqrt((positions_m[i, 0] - obstacle_centres_m[m, 0]) ** 2 + (positions_m[i, 1] - obstacle_centres_m[m, 1]) ** 2)
                - obstacle_radii_m[m]
            )
            if i == 0 and edge < ms.leader_min_m[run, m]:
                ms.leader_min_m[run, m] = edge
            if edge < ms.fleet_min_m[run, m]:
                ms.fleet_min_m[run, m] = edge
                ms.closest_agent[run, m] = i
            if edge <= 0.0 and math.isnan(ms.first_contact_s[run, i, m]):
                ms.first_contact_s[run, i, m] = t_s
    pair2 = ms.min_pair_m[run] ** 2
    for i in range(n):
        for j in range(i + 1, n):
            pair2 = min(pair2, (positions_m[i, 0] - positions_m[j, 0]) ** 2 + (positions_m[i, 1] - positions_m[j, 1]) ** 2)
    ms.min_pair_m[run] = math.sqrt(pair2)
    if n > 1:
        sq = 0.0
        for i in range(1, n):
            ex = positions_m[i, 0] - positions_m[0, 0] - scale * ms.follower_offsets_m[i - 1, 0]
            ey = positions_m[i, 1] - positions_m[0, 1] - scale * ms.follower_offsets_m[i - 1, 1]
            sq += ex * ex + ey * ey
        rms = math.sqrt(sq / (n - 1))
        ms.rms_final_m[run] = rms
        ms.rms_max_m[run] = max(ms.rms_max_m[run], rms)
    ms.min_scale[run] = min(ms.min_scale[run], scale)
    if scale < 1.0 and math.isnan(ms.first_shrink_s[run]):
        ms.first_shrink_s[run] = t_s
    for i in range(n):
        speed = math.sqrt(velocities_m_s[i, 0] ** 2 + velocities_m_s[i, 1] ** 2)
        ms.max_speed_m_s[run] = max(ms.max_speed_m_s[run], speed)


@outlined_kernel
def copy_run(src: MetricsState, src_run: int, dst: MetricsState, dst_run: int) -> None:
    """Copy one run's figures between states (a parallel loop works on a private copy)."""
    dst.active[dst_run] = src.active[src_run]
    dst.reached[dst_run] = src.reached[src_run]
    dst.seeking_time_s[dst_run] = src.seeking_time_s[src_run]
    dst.last_t_s[dst_run] = src.last_t_s[src_run]
    dst.leader_min_m[dst_run] = src.leader_min_m[src_run]
    dst.fleet_min_m[dst_run] = src.fleet_min_m[src_run]
    dst.closest_agent[dst_run] = src.closest_agent[src_run]
    dst.first_contact_s[dst_run] = src.first_contact_s[src_run]
    dst.min_pair_m[dst_run] = src.min_pair_m[src_run]
    dst.rms_final_m[dst_run] = src.rms_final_m[src_run]
    dst.rms_max_m[dst_run] = src.rms_max_m[src_run]
    dst.min_scale[dst_run] = src.min_scale[src_run]
    dst.first_shrink_s[dst_run] = src.first_shrink_s[src_run]
    dst.max_speed_m_s[dst_run] = src.max_speed_m_s[src_run]


@outlined_kernel
def private_state(ms: MetricsState) -> MetricsState:
    """A one-run state with its own arrays, shaped like ``ms`` (see :func:`copy_run`)."""
    n, m = ms.first_contact_s.shape[1], ms.first_contact_s.shape[2]
    return MetricsState(
        np.zeros(1, dtype=np.bool_), np.zeros(1, dtype=np.bool_), np.zeros(1), np.zeros(1), np.zeros((1, m)),
        np.zeros((1, m)), np.zeros((1, m), dtype=np.int64), np.zeros((1, n, m)), np.zeros(1), np.zeros(1), np.zeros(1),
        np.zeros(1), np.zeros(1), np.zeros(1), ms.follower_offsets_m.copy(), ms.capture_radius_m, ms.stop_at_capture,
    )


def new_metrics_state(
    runs: int, agents: int, obstacles: int, offsets_m: np.ndarray, capture_radius_m: float, stop_at_capture: bool
) -> MetricsState:
    return MetricsState(
        active=np.ones(runs, dtype=np.bool_),
        reached=np.zeros(runs, dtype=np.bool_),
        seeking_time_s=np.full(runs, np.nan),
        last_t_s=np.zeros(runs),
        leader_min_m=np.full((runs, obstacles), np.inf),
        fleet_min_m=np.full((runs, obstacles), np.inf),
        closest_agent=np.zeros((runs, obstacles), dtype=np.int64),
        first_contact_s=np.full((runs, agents, obstacles), np.nan),
        min_pair_m=np.full(runs, np.inf),
        rms_final_m=np.zeros(runs),
        rms_max_m=np.zeros(runs),
        min_scale=np.ones(runs),
        first_shrink_s=np.full(runs, np.nan),
        max_speed_m_s=np.zeros(runs),
        follower_offsets_m=np.ascontiguousarray(offsets_m[1:] - offsets_m[0], dtype=float),
        capture_radius_m=float(capture_radius_m),
        stop_at_capture=bool(stop_at_capture),
    )


@kernel
def _observe_series(
    ms: MetricsState, t_s: np.ndarray, positions_m: np.ndarray, velocities_m_s: np.ndarray,
    source_centres_m: np.ndarray, obstacle_centres_m: np.ndarray, obstacle_radii_m: np.ndarray, scale: np.ndarray,
) -> None:
    for k in range(t_s.shape[0]):
        observe_sample(
            ms, 0, t_s[k], positions_m[k], velocities_m_s[k], source_centres_m[k, 0], source_centres_m[k, 1],
            obstacle_centres_m[k], obstacle_radii_m, scale[k],
        )


@dataclass
class ObstacleFigures:
    name: str
    leader_min_edge_distance_m: float
    fleet_min_edge_distance_m: float
    closest_agent: int
    """1-based."""


@dataclass
class RunFigures:
    """One run's figures, in the units and meaning of the result schema."""

    reached: bool
    seeking_time_s: float | None
    duration_s: float
    obstacles: list[ObstacleFigures]
    collisions: list[dict[str, object]]
    min_inter_agent_distance_m: float
    formation_rms_final_m: float
    formation_rms_max_m: float
    min_scale: float
    first_shrink_t_s: float | None
    max_speed_m_s: float
    agents: int
    extra: dict[str, object] = field(default_factory=dict)


def _none_if_nan(x: float) -> float | None:
    return None if math.isnan(x) else float(x)


class MetricsAccumulator:
    """Running figures of ``runs`` runs; :meth:`observe` takes a time series of one run."""

    def __init__(
        self, runs: int, agents: int, obstacle_names: tuple[str, ...], offsets_m: np.ndarray,
        capture_radius_m: float, stop_at_capture: bool,
    ) -> None:
        self.names = obstacle_names
        self.agents = agents
        self.state = new_metrics_state(runs, agents, len(obstacle_names), offsets_m, capture_radius_m, stop_at_capture)

    @property
    def all_done(self) -> bool:
        return not self.state.active.any()

    def observe(
        self, t_s: np.ndarray, positions_m: np.ndarray, velocities_m_s: np.ndarray, source_centres_m: np.ndarray,
        obstacle_centres_m: np.ndarray, obstacle_radii_m: np.ndarray, scale: np.ndarray,
    ) -> None:
        """Fold a series of ``T`` samples of run 0 in: positions/velocities (T, N, 2), centres (T, 2),
        obstacle centres (T, M, 2), scale (T,)."""
        c = np.ascontiguousarray
        _observe_series(
            self.state, c(t_s, dtype=float), c(positions_m, dtype=float), c(velocities_m_s, dtype=float),
            c(source_centres_m, dtype=float), c(obstacle_centres_m, dtype=float).reshape(len(t_s), -1, 2),
            c(obstacle_radii_m, dtype=float), c(scale, dtype=float),
        )

    def figures(self, run: int = 0) -> RunFigures:
        s = self.state
        obstacles = [
            ObstacleFigures(name, float(s.leader_min_m[run, k]), float(s.fleet_min_m[run, k]), int(s.closest_agent[run, k]) + 1)
            for k, name in enumerate(self.names)
        ]
        contacts = s.first_contact_s[run]
        collisions: list[dict[str, object]] = [
            {"agent": int(i) + 1, "obstacle": self.names[k], "t_s": float(contacts[i, k])}
            for i, k in zip(*np.nonzero(~np.isnan(contacts)), strict=True)
        ]
        collisions.sort(key=lambda c: (c["t_s"], c["agent"]))
        return RunFigures(
            reached=bool(s.reached[run]),
            seeking_time_s=_none_if_nan(s.seeking_time_s[run]),
            duration_s=float(s.last_t_s[run]),
            obstacles=obstacles,
            collisions=collisions,
            min_inter_agent_distance_m=float(s.min_pair_m[run]),
            formation_rms_final_m=float(s.rms_final_m[run]),
            formation_rms_max_m=float(s.rms_max_m[run]),
            min_scale=float(s.min_scale[run]),
            first_shrink_t_s=_none_if_nan(s.first_shrink_s[run]),
            max_speed_m_s=float(s.max_speed_m_s[run]),
            agents=self.agents,
        )
