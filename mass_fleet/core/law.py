"""The strategic control law (Eq. 21) for one control tick, from an agent's own data only.

``u_i = k_F sum_j a_ij (s (r_Fi - r_Fj) - (r_i - r_j)) + k_v (g_i - gamma v_i) + k_r F_i``

Order within a tick (MODEL.md): measure, estimate ``g_hat_i``, update the filtered ``g_i``, then
compute ``u_i`` from the updated ``g_i``. One exchange per tick: the neighbours' consensus errors
``e_j`` are those they published with this tick's sample, i.e. from their previous tick.

:func:`agent_tick_kernel` is the law. A companion process calls it through :func:`agent_tick`
with its own reading and its ``K`` neighbours' data; the simulator calls the very same kernel
for every agent of every run from its compiled loop.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from mass_fleet.core.jit import kernel, kernel_array

from mass_fleet.core.consensus import consensus_rate
from mass_fleet.core.dynamics import clip_norm
from mass_fleet.core.formation import formation_term
from mass_fleet.core.gradient import estimate_gradient
from mass_fleet.core.repulsion import agent_repulsion, mapf_force, vapf_force

MAPF = 0
VAPF = 1
AVOIDANCE_METHODS = {"mapf": MAPF, "vapf": VAPF}


class LawParams(NamedTuple):
    """Everything the law needs besides data: gains, limits, the control period."""

    k_f: float
    k_v: float
    k_rep: float
    k_r: float
    gamma: float
    beta: float
    period_s: float
    avoidance: int
    """``MAPF`` or ``VAPF``."""
    rho0_m: float
    rho_floor_m: float
    k_rep_vapf: float
    k_vir: float
    accel_max_m_s2: float
    shrink_zeta: float
    """Scale to shrink to near obstacles (1 = never shrinks)."""
    shrink_d0_m: float
    """The leader shrinks the formation when its nearest obstacle edge is this close..."""
    shrink_hysteresis_m: float
    """...and grows it back only once that edge is farther than ``d0 + hysteresis``."""
    shrink_rate_per_s: float
    """Largest change of the scale per second."""
    agent_repulsion: bool
    """Optional agent-to-agent repulsion (MODEL.md, beyond the paper); the three below apply."""
    k_agent: float = 0.0
    rho0_agent_m: float = 1.0
    agent_radius_m: float = 0.0


@kernel
def agent_tick_kernel(
    position_m: np.ndarray,
    velocity_m_s: np.ndarray,
    psi: float,
    source_range_m: float,
    obstacle_centres_m: np.ndarray,
    obstacle_radii_m: np.ndarray,
    obstacle_perceived: np.ndarray,
    offset_m: np.ndarray,
    nbr_sample_positions_m: np.ndarray,
    nbr_psi: np.ndarray,
    nbr_positions_now_m: np.ndarray,
    nbr_errors: np.ndarray,
    nbr_offsets_m: np.ndarray,
    nbr_valid: np.ndarray,
    filtered_gradient: np.ndarray,
    estimate: np.ndarray,
    scale: float,
    p: LawParams,
) -> tuple[float, float, float, float, float, float, float, float, bool]:
    """One tick of Eq. 21 for one agent (arguments as in :class:`Perception`, :class:`NeighbourData`).

    Returns ``(ux, uy, gx, gy, g_hat_x, g_hat_y, ex, ey, well_posed)``: the clipped acceleration,
    the new filtered gradient, the estimate, this tick's consensus error and the stencil flag.
    """
    ghx, ghy, ok = estimate_gradient(position_m, psi, nbr_sample_positions_m, nbr_psi, nbr_valid, estimate)
    ex = ghx - filtered_gradient[0]
    ey = ghy - filtered_gradient[1]
    rx, ry = consensus_rate(ex, ey, nbr_errors, nbr_valid, p.beta)
    gx = filtered_gradient[0] + p.period_s * rx
    gy = filtered_gradient[1] + p.period_s * ry
    ux, uy = formation_term(position_m, offset_m, nbr_positions_now_m, nbr_offsets_m, nbr_valid, scale, p.k_f)
    ux += p.k_v * (gx - p.gamma * velocity_m_s[0])
    uy += p.k_v * (gy - p.gamma * velocity_m_s[1])
    if p.avoidance == MAPF:
        fx, fy = mapf_force(
            position_m, obstacle_centres_m, obstacle_radii_m, obstacle_perceived,
            source_range_m, p.k_rep, p.rho0_m, p.rho_floor_m,
        )
    else:
        fx, fy = vapf_force(
            position_m, obstacle_centres_m, obstacle_radii_m, obstacle_perceived,
            gx, gy, p.k_rep_vapf, p.k_vir, p.rho0_m, p.rho_floor_m,
        )
    if p.agent_repulsion:
        ax, ay = agent_repulsion(
            position_m, nbr_positions_now_m, nbr_valid, p.k_agent, p.rho0_agent_m, p.agent_radius_m, p.rho_floor_m
        )
        fx += ax
        fy += ay
    ux, uy = clip_norm(ux + p.k_r * fx, uy + p.k_r * fy, p.accel_max_m_s2)
    return ux, uy, gx, gy, ghx, ghy, ex, ey, ok


@dataclass(frozen=True)
class AgentMemory:
    """What an agent carries from one tick to the next; all zero at release (``g_i(0) = 0``)."""

    filtered_gradient: np.ndarray
    """``g_i`` (2,)."""
    estimate: np.ndarray
    """Last well-posed ``g_hat_i`` (2,), kept when the stencil degenerates."""
    consensus_error: np.ndarray
    """``e_i`` (2,) of this tick, published with the next tick's sample."""

    @classmethod
    def zeros(cls) -> AgentMemory:
        return cls(np.zeros(2), np.zeros(2), np.zeros(2))


@dataclass(frozen=True)
class Perception:
    """An agent's own sensor picture this tick."""

    position_m: np.ndarray
    """(2,) own position ``r_i``."""
    velocity_m_s: np.ndarray
    """(2,) own velocity ``v_i``."""
    psi: float
    """Own field reading."""
    source_range_m: float
    """``rho_t``; 1 when the scenario switches the range beacon off."""
    obstacle_centres_m: np.ndarray
    """(M, 2) obstacle centres."""
    obstacle_radii_m: np.ndarray
    """(M,) radii."""
    obstacle_perceived: np.ndarray
    """(M,) bool, which obstacles the agent senses this tick."""


@dataclass(frozen=True)
class NeighbourData:
    """What the agent received from its ``K`` neighbour slots for this tick."""

    sample_positions_m: np.ndarray
    """(K, 2) ``r_j`` as measured with ``psi_j`` (a consistent pair, for the gradient)."""
    psi: np.ndarray
    """(K,) ``psi_j``."""
    positions_now_m: np.ndarray
    """(K, 2) ``r_j + v_j (t - t_j)``, propagated to the agent's time (formation, repulsion)."""
    consensus_errors: np.ndarray
    """(K, 2) ``e_j`` from the neighbour's previous tick."""
    offsets_m: np.ndarray
    """(K, 2) ``r_Fj``."""
    valid: np.ndarray
    """(K,) bool; False for neighbours missing this tick."""


@dataclass(frozen=True)
class TickOutput:
    accel_m_s2: np.ndarray
    """(2,) the commanded acceleration ``u_i`` after norm clipping."""
    memory: AgentMemory
    gradient_well_posed: bool
    """False when the stencil degenerated and the previous ``g_hat`` was kept."""


def agent_tick(
    me: Perception, offset_m: np.ndarray, neighbours: NeighbourData, memory: AgentMemory, scale: float, params: LawParams
) -> TickOutput:
    """One control tick of Eq. 21 for one agent, from its own and its neighbours' data only."""
    def f(a: object, dtype: type) -> np.ndarray:
        return kernel_array(np.ascontiguousarray(a, dtype=dtype))

    def pairs(a: object) -> np.ndarray:
        """``a`` as (N, 2) floats (``ndarray.reshape``: ``np.reshape`` adds a Python call to each)."""
        return kernel_array(np.ascontiguousarray(a, dtype=float).reshape(-1, 2))

    ux, uy, gx, gy, ghx, ghy, ex, ey, ok = agent_tick_kernel(
        f(me.position_m, dtype=float), f(me.velocity_m_s, dtype=float), float(me.psi), float(me.source_range_m),
        pairs(me.obstacle_centres_m), f(me.obstacle_radii_m, dtype=float),
        f(me.obstacle_perceived, dtype=bool), f(offset_m, dtype=float),
        pairs(neighbours.sample_positions_m), f(neighbours.psi, dtype=float),
        pairs(neighbours.positions_now_m),
        pairs(neighbours.consensus_errors),
        pairs(neighbours.offsets_m), f(neighbours.valid, dtype=bool),
        f(memory.filtered_gradient, dtype=float), f(memory.estimate, dtype=float), float(scale), params,
    )
    memory = AgentMemory(np.array((gx, gy)), np.array((ghx, ghy)), np.array((ex, ey)))
    return TickOutput(np.array((ux, uy)), memory, bool(ok))
