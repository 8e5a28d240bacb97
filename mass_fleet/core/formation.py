"""Formation keeping and the leader-decided shrink (the paper's Algorithm 1, MODEL.md).

The formation term pulls agent ``i`` towards its offsets relative to its neighbours, scaled by the
shrink factor that agent 1 decides and shares: ``k_F sum_j a_ij (s (r_Fi - r_Fj) - (r_i - r_j))``.
"""

from __future__ import annotations

import numpy as np
from mass_fleet.core.jit import kernel


@kernel
def formation_term(
    position_m: np.ndarray,
    offset_m: np.ndarray,
    neighbour_positions_m: np.ndarray,
    neighbour_offsets_m: np.ndarray,
    valid: np.ndarray,
    scale: float,
    k_f: float,
) -> tuple[float, float]:
    """Formation acceleration of Eq. 21 for one agent.

    Parameters
    ----------
    position_m : (2,) own position ``r_i``
    offset_m : (2,) own formation offset ``r_Fi``
    neighbour_positions_m : (K, 2) ``r_j``, propagated to the agent's time
    neighbour_offsets_m : (K, 2) ``r_Fj``
    valid : (K,) bool, live neighbour slots
    scale : shrink factor applied to the offsets
    k_f : formation gain

    Returns
    -------
    Zero when the agent sits exactly in (scaled) formation with its neighbours.
    """
    fx = fy = 0.0
    for k in range(valid.shape[0]):
        if valid[k]:
            fx += scale * (offset_m[0] - neighbour_offsets_m[k, 0]) - (position_m[0] - neighbour_positions_m[k, 0])
            fy += scale * (offset_m[1] - neighbour_offsets_m[k, 1]) - (position_m[1] - neighbour_positions_m[k, 1])
    return k_f * fx, k_f * fy


@kernel
def shrink_step(
    scale: float, target: float, nearest_edge_m: float, zeta: float, d0_m: float, hysteresis_m: float,
    rate_per_s: float, period_s: float,
) -> tuple[float, float]:
    """One leader tick of the shrink decision: new ``(scale, target)``.

    The target drops to ``zeta`` at ``d <= d0`` and returns to 1 only at ``d > d0 + hysteresis``,
    so it does not flicker at the threshold; the scale follows at most ``rate * Tc`` per tick.
    """
    if nearest_edge_m <= d0_m:
        target = zeta
    elif nearest_edge_m > d0_m + hysteresis_m:
        target = 1.0
    step = rate_per_s * period_s
    return scale + min(max(target - scale, -step), step), target
