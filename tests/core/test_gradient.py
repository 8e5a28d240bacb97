"""Least-squares gradient (Eq. 5-8)."""

import numpy as np
import pytest

from helpers import assert_vec_close
from mass_fleet.core.gradient import estimate_gradient
from mass_fleet.core.world import field_value

HEX = np.array([[5.0, 0.0], [2.5, 4.330127], [-2.5, 4.330127], [-5.0, 0.0], [-2.5, -4.330127], [2.5, -4.330127]])


def test_that_a_linear_field_is_recovered_exactly():
    # given psi = 3 + 0.7 x - 1.9 y sampled at a hexagon around an agent at (10, -4)
    g_true = np.array([0.7, -1.9])
    me = np.array([10.0, -4.0])
    nbrs = me + HEX
    psi = lambda p: 3.0 + p @ g_true  # noqa: E731
    # when the agent estimates its gradient
    gx, gy, ok = estimate_gradient(me, psi(me), nbrs, psi(nbrs), np.ones(6, bool), np.zeros(2))
    # then it is exact to rounding
    assert ok
    assert_vec_close([gx, gy], g_true, atol=1e-12)


def test_that_it_equals_numpy_lstsq_on_an_irregular_stencil():
    rng = np.random.default_rng(3)
    me = rng.normal(size=2)
    nbrs = me + rng.normal(scale=4.0, size=(5, 2))
    psi_me, psi_n = rng.normal(), rng.normal(size=5)
    gx, gy, ok = estimate_gradient(me, psi_me, nbrs, psi_n, np.ones(5, bool), np.zeros(2))
    expected = np.linalg.lstsq(nbrs - me, psi_n - psi_me, rcond=None)[0]
    assert ok
    assert_vec_close([gx, gy], expected, atol=1e-12)


def test_that_invalid_slots_are_ignored():
    me = np.zeros(2)
    nbrs = np.vstack([HEX, [[1e3, 1e3]]])
    psi = np.append(HEX @ [1.0, 2.0], 1e9)  # the last slot is garbage
    valid = np.array([True] * 6 + [False])
    gx, gy, ok = estimate_gradient(me, 0.0, nbrs, psi, valid, np.zeros(2))
    assert ok
    assert_vec_close([gx, gy], [1.0, 2.0], atol=1e-12)


@pytest.mark.parametrize("h", [0.5, 1.0, 2.0])
def test_that_the_error_on_a_gaussian_shrinks_linearly_with_the_stencil(h):
    # given the paper's field and a hexagonal stencil of radius h on its flank
    centre, amps, widths = np.array([65.0, 20.0]), np.array([20.0, 45.0]), np.array([[20.0, 20.0], [70.0, 70.0]])
    me = np.array([30.0, 5.0])
    nbrs = me + HEX / 5.0 * h
    eps = 1e-6
    true = np.array([
        (field_value(me + [eps, 0], centre, amps, widths) - field_value(me - [eps, 0], centre, amps, widths)) / (2 * eps),
        (field_value(me + [0, eps], centre, amps, widths) - field_value(me - [0, eps], centre, amps, widths)) / (2 * eps),
    ])
    gx, gy, _ = estimate_gradient(me, field_value(me, centre, amps, widths), nbrs,
                                  field_value(nbrs, centre, amps, widths), np.ones(6, bool), np.zeros(2))
    err = np.hypot(gx - true[0], gy - true[1])
    # then the error is O(h): below a constant times h (the constant from the field's curvature)
    curvature_bound = 2 * (20 / 20**2 + 45 / 70**2)  # |Hessian| bound of the two Gaussians
    assert err <= 0.5 * curvature_bound * h
    assert err > 0  # a Gaussian is not linear: the estimate is not exact


def test_that_the_error_halves_when_the_stencil_halves():
    centre, amps, widths = np.array([65.0, 20.0]), np.array([20.0, 45.0]), np.array([[20.0, 20.0], [70.0, 70.0]])
    me = np.array([40.0, 0.0])
    asym = np.array([[5.0, 0.0], [1.0, 4.0], [-3.0, 2.0]])  # an asymmetric stencil: first-order error

    def error(h):
        nbrs = me + asym * h
        g = estimate_gradient(me, field_value(me, centre, amps, widths), nbrs, field_value(nbrs, centre, amps, widths),
                              np.ones(3, bool), np.zeros(2))
        eps = 1e-6
        tx = (field_value(me + [eps, 0], centre, amps, widths) - field_value(me - [eps, 0], centre, amps, widths)) / (2 * eps)
        ty = (field_value(me + [0, eps], centre, amps, widths) - field_value(me - [0, eps], centre, amps, widths)) / (2 * eps)
        return np.hypot(g[0] - tx, g[1] - ty)

    ratio = error(0.2) / error(0.1)
    assert 1.7 < ratio < 2.3  # first order: halving h halves the error


def test_that_a_collinear_stencil_keeps_the_previous_estimate():
    # given neighbours in line with the agent (the degenerate case MODEL.md warns about)
    me = np.zeros(2)
    nbrs = np.array([[1.0, 1.0], [2.0, 2.0], [-1.0, -1.0]])
    previous = np.array([0.3, -0.2])
    gx, gy, ok = estimate_gradient(me, 0.0, nbrs, np.array([1.0, 2.0, -1.0]), np.ones(3, bool), previous)
    assert not ok
    assert (gx, gy) == (0.3, -0.2)


def test_that_fewer_than_two_neighbours_keep_the_previous_estimate():
    valid = np.array([True, False, False])
    gx, gy, ok = estimate_gradient(np.zeros(2), 0.0, HEX[:3], np.ones(3), valid, np.array([1.0, 2.0]))
    assert not ok and (gx, gy) == (1.0, 2.0)
