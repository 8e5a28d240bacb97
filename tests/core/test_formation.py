"""Formation term and the leader's shrink decision (Algorithm 1, MODEL.md)."""

import numpy as np

from mass_fleet.core.formation import formation_term, shrink_step
from mass_fleet.config.hexfleet import hex_formation

OFFSETS = np.array(hex_formation(1, 5.0)[0])
EDGES = hex_formation(1, 5.0)[1]
NBRS = {i: [b - 1 for a, b in EDGES if a - 1 == i] + [a - 1 for a, b in EDGES if b - 1 == i] for i in range(7)}


def term(i, positions, scale, k_f=0.5):
    nb = NBRS[i]
    return np.array(formation_term(positions[i], OFFSETS[i], positions[nb], OFFSETS[nb], np.ones(len(nb), bool), scale, k_f))


def test_that_the_formation_term_is_zero_in_formation():
    for scale in (1.0, 0.4):
        positions = np.array([12.0, -3.0]) + scale * OFFSETS
        for i in range(7):
            assert np.hypot(*term(i, positions, scale)) < 1e-12


def test_that_a_displaced_agent_is_pulled_back():
    positions = OFFSETS.copy()
    positions[1] += [1.0, 0.0]  # agent 2 one metre too far ahead
    f = term(1, positions, 1.0)
    assert f[0] == -0.5 * 3 * 1.0 and abs(f[1]) < 1e-12  # three neighbours each pull k_F * 1 m


SHRINK = dict(zeta=0.4, d0_m=8.0, hysteresis_m=1.0, rate_per_s=0.2)


def run_shrink(distances, period=0.1, scale=1.0, target=1.0):
    out = []
    for d in distances:
        scale, target = shrink_step(scale, target, d, SHRINK["zeta"], SHRINK["d0_m"], SHRINK["hysteresis_m"], SHRINK["rate_per_s"], period)
        out.append((scale, target))
    return out


def test_that_the_scale_moves_at_most_rate_per_second():
    trace = run_shrink([5.0] * 40)  # 4 s near an obstacle
    scales = [s for s, _ in trace]
    assert abs(scales[0] - 0.98) < 1e-12  # 0.2/s * 0.1 s
    assert max(abs(b - a) for a, b in zip([1.0] + scales, scales)) <= 0.02 + 1e-12
    assert abs(scales[-1] - 0.4) < 1e-12  # reached after 3 s and stays


def test_that_the_target_has_hysteresis():
    # within d0 -> shrink; between d0 and d0 + 1 -> keep shrinking; beyond -> grow back
    trace = run_shrink([7.9, 8.5, 8.99, 9.0, 9.01, 8.5])
    targets = [t for _, t in trace]
    assert targets == [0.4, 0.4, 0.4, 0.4, 1.0, 1.0]
    # and from afar, the band does not trigger a shrink
    assert [t for _, t in run_shrink([8.5, 8.2])] == [1.0, 1.0]
