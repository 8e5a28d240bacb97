"""Artificial potential fields pushing an agent off obstacles (and, optionally, its neighbours).

MAPF, the paper's method (Eq. 16-18): ``F = k_rep (1/rho - 1/rho0) (rho_t / rho^2) drho/dX``.
VAPF, the baseline of [27] (Eq. 13-15) as MODEL.md makes it continuous and directional:
``F = k_rep_vapf (1 - rho/rho0) / rho^2 drho/dX + k_vir (1/rho - 1/rho0) t_hat``, ``t_hat`` the
repulsion direction turned 90 degrees towards the agent's filtered gradient (a tie turns
counter-clockwise). Both vanish beyond ``rho0`` and are summed over the perceived obstacles;
``rho`` is clamped at a positive floor, so touching an edge gives a large but finite push.
"""

from __future__ import annotations

import math

import numpy as np
from mass_fleet.core.jit import kernel


@kernel
def _edge(px: float, py: float, cx: float, cy: float, radius: float, floor: float) -> tuple[float, float, float]:
    """``(rho, drho/dX)`` for one disc; the direction is zero at the very centre."""
    dx, dy = px - cx, py - cy
    dist = math.sqrt(dx * dx + dy * dy)
    if dist > 0.0:
        dx, dy = dx / dist, dy / dist
    else:
        dx, dy = 0.0, 0.0
    return max(dist - radius, floor), dx, dy


@kernel
def mapf_force(
    position_m: np.ndarray,
    centres_m: np.ndarray,
    radii_m: np.ndarray,
    perceived: np.ndarray,
    source_range_m: float,
    k_rep: float,
    rho0_m: float,
    rho_floor_m: float,
) -> tuple[float, float]:
    """Eq. 18 summed over perceived obstacles within ``rho0``.

    Parameters
    ----------
    position_m : (2,) agent position
    centres_m : (M, 2) obstacle centres
    radii_m : (M,) radii
    perceived : (M,) bool, obstacles the agent senses
    source_range_m : ``rho_t``, the agent's range to the source (1 when switched off)
    k_rep, rho0_m, rho_floor_m : gain, influence distance, clamp
    """
    fx = fy = 0.0
    for m in range(radii_m.shape[0]):
        if not perceived[m]:
            continue
        rho, ux, uy = _edge(position_m[0], position_m[1], centres_m[m, 0], centres_m[m, 1], radii_m[m], rho_floor_m)
        if rho <= rho0_m:
            mag = k_rep * (1.0 / rho - 1.0 / rho0_m) * source_range_m / (rho * rho)
            fx += mag * ux
            fy += mag * uy
    return fx, fy


@kernel
def vapf_force(
    position_m: np.ndarray,
    centres_m: np.ndarray,
    radii_m: np.ndarray,
    perceived: np.ndarray,
    gradient_x: float,
    gradient_y: float,
    k_rep_vapf: float,
    k_vir: float,
    rho0_m: float,
    rho_floor_m: float,
) -> tuple[float, float]:
    """Eq. 13-15: radial part plus tangential virtual force, summed over perceived obstacles.

    ``(gradient_x, gradient_y)`` is the agent's filtered ``g_i``; it picks the side to slide round on.
    """
    fx = fy = 0.0
    gx, gy = gradient_x, gradient_y
    for m in range(radii_m.shape[0]):
        if not perceived[m]:
            continue
        rho, ux, uy = _edge(position_m[0], position_m[1], centres_m[m, 0], centres_m[m, 1], radii_m[m], rho_floor_m)
        if rho > rho0_m:
            continue
        radial = k_rep_vapf * (1.0 - rho / rho0_m) / (rho * rho)
        virtual = k_vir * (1.0 / rho - 1.0 / rho0_m)
        tx, ty = -uy, ux  # counter-clockwise turn
        if tx * gx + ty * gy < 0.0:
            tx, ty = -tx, -ty
        fx += radial * ux + virtual * tx
        fy += radial * uy + virtual * ty
    return fx, fy


@kernel
def agent_repulsion(
    position_m: np.ndarray,
    neighbour_positions_m: np.ndarray,
    valid: np.ndarray,
    k_agent: float,
    rho0_agent_m: float,
    agent_radius_m: float,
    rho_floor_m: float,
) -> tuple[float, float]:
    """Optional neighbour-to-neighbour repulsion (MODEL.md, beyond the paper).

    ``rho = |r_i - r_j| - 2 agent_radius``; for ``rho <= rho0_agent``,
    ``F = k_agent (1/rho - 1/rho0_agent) / rho^2 (r_i - r_j)/|r_i - r_j|``.
    """
    fx = fy = 0.0
    for k in range(valid.shape[0]):
        if not valid[k]:
            continue
        rho, ux, uy = _edge(
            position_m[0], position_m[1], neighbour_positions_m[k, 0], neighbour_positions_m[k, 1],
            2.0 * agent_radius_m, rho_floor_m,
        )
        if rho <= rho0_agent_m:
            mag = k_agent * (1.0 / rho - 1.0 / rho0_agent_m) / (rho * rho)
            fx += mag * ux
            fy += mag * uy
    return fx, fy
