"""Double-integrator agents (Eq. 19-20) with the scenario's acceleration and speed limits."""

from __future__ import annotations

import math

from mass_fleet.core.jit import kernel


@kernel
def clip_norm(x: float, y: float, max_norm: float) -> tuple[float, float]:
    """Scale ``(x, y)`` down to ``max_norm`` if longer, keeping its direction."""
    norm = math.sqrt(x * x + y * y)
    if norm > max_norm:
        return x * max_norm / norm, y * max_norm / norm
    return x, y


@kernel
def integrate(
    px: float, py: float, vx: float, vy: float, ax: float, ay: float, dt_s: float, speed_max_m_s: float
) -> tuple[float, float, float, float]:
    """Advance ``dr/dt = v, dv/dt = u`` by ``dt`` under a constant ``u``: new ``(px, py, vx, vy)``.

    Exact for a constant acceleration (``r += v dt + u dt^2 / 2``) while the speed limit does not
    bite; when it does, the velocity is clipped by its norm and the position follows the mean of
    the two velocities.
    """
    nvx, nvy = clip_norm(vx + ax * dt_s, vy + ay * dt_s, speed_max_m_s)
    return px + 0.5 * (vx + nvx) * dt_s, py + 0.5 * (vy + nvy) * dt_s, nvx, nvy
