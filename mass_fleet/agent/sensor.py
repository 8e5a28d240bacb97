"""The companion's simulated sensor driver: the world's truth sampled at the vehicle's position.

It is the agent's only source of ``psi_i``, the source range ``rho_t`` and obstacle perception; a
real driver (gas sensor, range beacon, lidar) would replace it and leave the law untouched. The
noise stream is the simulator's, so a fleet and a simulation of the same seed read the same noise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mass_fleet.comms.messages import WorldTruth
from mass_fleet.core.sensing import perceive_obstacles, sensor_noise_stream, source_range
from mass_fleet.core.world import gaussian_sum


@dataclass(frozen=True)
class Reading:
    psi: float
    source_range_m: float
    obstacle_centres_m: np.ndarray
    obstacle_radii_m: np.ndarray
    perceived: np.ndarray
    nearest_edge_m: float
    """Distance to the nearest perceived obstacle edge (inf: none), for the leader's shrink."""


class SimulatedSensors:
    def __init__(self, seed: int, agent_id: int, agents: int, noise_std: float, range_beacon: bool,
                 sensing_range_m: float | None) -> None:
        self._noise = sensor_noise_stream(seed)
        self._index = agent_id - 1
        self._agents = agents
        self.noise_std = noise_std
        self.range_beacon = range_beacon
        self.sensing_range_m = math.inf if sensing_range_m is None else sensing_range_m

    def read(self, truth: WorldTruth, position_m: np.ndarray) -> Reading:
        """One reading per control tick (each draws one noise sample)."""
        amplitudes = np.array([g.amplitude for g in truth.gaussians], dtype=float)
        widths = np.array([[g.sigma_x_m, g.sigma_y_m] for g in truth.gaussians], dtype=float).reshape(-1, 2)
        cx, cy = truth.source_m
        x, y = float(position_m[0]), float(position_m[1])
        noise = self.noise_std * self._noise.standard_normal(self._agents)[self._index] if self.noise_std else 0.0
        psi = gaussian_sum(amplitudes, widths, cx, cy, x, y) + noise
        centres = np.array([[o.x_m, o.y_m] for o in truth.obstacles], dtype=float).reshape(-1, 2)
        radii = np.array([o.radius_m for o in truth.obstacles], dtype=float)
        perceived = np.zeros(len(radii), dtype=np.bool_)
        nearest = perceive_obstacles(x, y, centres, radii, self.sensing_range_m, perceived)
        return Reading(psi, source_range(x, y, cx, cy, self.range_beacon), centres, radii, perceived, nearest)
