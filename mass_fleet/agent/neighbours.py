"""From the bus's newest samples to the law's :class:`NeighbourData` (fixed slot per neighbour).

A neighbour counts for this tick only if its data is fresh: in lockstep, its state of this very
tick; in realtime, younger than ``max_age_s`` by our receive clock. Its position is propagated to
our time for the formation term, ``r_j + v_j (t - t_j)``; the gradient keeps the consistent measured
pair ``(r_j, psi_j)`` (MODEL.md).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from mass_fleet.comms.endpoint_base import Received
from mass_fleet.core.law import NeighbourData


def neighbour_data(
    slots: Sequence[int],
    offsets_m: np.ndarray,
    received: Mapping[int, Received],
    t_s: float,
    *,
    tick: int | None = None,
    now_s: float | None = None,
    max_age_s: float = float("inf"),
) -> NeighbourData:
    """Build the law's neighbour arrays.

    Parameters
    ----------
    slots : neighbour ids, one slot each, in a fixed order
    offsets_m : (K, 2) their formation offsets, same order
    received : newest sample per neighbour id
    t_s : our sample time (sim time since release), to propagate neighbour positions to
    tick : lockstep: only states of this tick count
    now_s, max_age_s : realtime: only samples received within ``max_age_s`` of ``now_s`` count
    """
    k = len(slots)
    sample = np.zeros((k, 2))
    now_pos = np.zeros((k, 2))
    psi = np.zeros(k)
    errors = np.zeros((k, 2))
    valid = np.zeros(k, dtype=np.bool_)
    for s, j in enumerate(slots):
        r = received.get(j)
        if r is None:
            continue
        st = r.state
        if tick is not None and st.tick != tick:
            continue
        if now_s is not None and now_s - r.received_at_s > max_age_s:
            continue
        valid[s] = True
        sample[s] = st.pos_m
        psi[s] = st.psi
        errors[s] = st.consensus_error
        dt = t_s - st.t_s
        now_pos[s] = (st.pos_m[0] + st.vel_m_s[0] * dt, st.pos_m[1] + st.vel_m_s[1] * dt)
    return NeighbourData(sample, psi, now_pos, errors, np.asarray(offsets_m, dtype=float), valid)
