"""Gradient consensus filter (Eq. 10-12): one agent's update from its neighbours' errors.

``dg_i/dt = beta * (sum_j a_ij (e_i - e_j) + (1 + d_i) e_i)`` with ``e_i = g_hat_i - g_i``; stacked,
``dg/dt = beta (I + Delta + L)(g_hat - g)``. Integrated by forward Euler over the control period,
which is stable only for ``beta * Tc < 2 / lambda_max(I + Delta + L)`` (checked at load). A
neighbour whose data is missing this tick drops out as if its edge were absent, so ``d_i`` counts
only the valid slots.
"""

from __future__ import annotations

import numpy as np
from mass_fleet.core.jit import kernel


@kernel
def consensus_rate(
    own_error_x: float, own_error_y: float, neighbour_errors: np.ndarray, valid: np.ndarray, beta: float
) -> tuple[float, float]:
    """``dg_i/dt`` for one agent.

    Parameters
    ----------
    own_error_x, own_error_y : ``e_i``
    neighbour_errors : (K, 2) ``e_j`` per neighbour slot
    valid : (K,) bool, live neighbour slots
    beta : consensus gain
    """
    ex, ey = own_error_x, own_error_y
    rx, ry = ex, ey
    for k in range(valid.shape[0]):
        if valid[k]:
            rx += ex + (ex - neighbour_errors[k, 0])
            ry += ey + (ey - neighbour_errors[k, 1])
    return beta * rx, beta * ry
