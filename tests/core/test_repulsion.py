"""MAPF (Eq. 16-18), VAPF (Eq. 13-15) and the optional agent repulsion."""

import math

import numpy as np
import pytest

from mass_fleet.core.repulsion import agent_repulsion, mapf_force, vapf_force

CENTRE = np.array([[0.0, 0.0]])
RADIUS = np.array([2.0])
SEEN = np.array([True])


def mapf(pos, rho_t=1.0, k_rep=0.01, rho0=5.0, floor=0.05, perceived=SEEN):
    return np.array(mapf_force(np.array(pos, float), CENTRE, RADIUS, perceived, rho_t, k_rep, rho0, floor))


def vapf(pos, g, k_rep=1.0, k_vir=2.0, rho0=5.0, floor=0.05):
    return np.array(vapf_force(np.array(pos, float), CENTRE, RADIUS, SEEN, g[0], g[1], k_rep, k_vir, rho0, floor))


def test_that_mapf_has_the_magnitude_of_eq_18_and_points_away():
    # agent 3 m east of a radius-2 disc: rho = 1, rho_t = 40
    f = mapf([0.0, 3.0], rho_t=40.0)
    expected = 0.01 * (1 / 1.0 - 1 / 5.0) * 40.0 / 1.0**2
    assert math.isclose(np.hypot(*f), expected, rel_tol=1e-12)
    assert f[0] == 0.0 and f[1] > 0


def test_that_mapf_scales_with_the_source_range():
    assert math.isclose(mapf([3.0, 0.0], rho_t=10.0)[0], 10.0 * mapf([3.0, 0.0], rho_t=1.0)[0], rel_tol=1e-12)


@pytest.mark.parametrize("distance", [7.0 + 1e-9, 8.0, 50.0])
def test_that_forces_vanish_beyond_rho0(distance):
    assert np.all(mapf([distance, 0.0]) == 0.0)
    assert np.all(vapf([distance, 0.0], [1.0, 0.0]) == 0.0)


def test_that_forces_are_continuous_at_rho0():
    assert np.hypot(*mapf([7.0 - 1e-9, 0.0])) < 1e-10
    assert np.hypot(*vapf([7.0 - 1e-9, 0.0], [1.0, 0.0])) < 1e-8


@pytest.mark.parametrize("pos", [[2.0, 0.0], [1.0, 0.0], [0.0, 0.0]])
def test_that_touching_or_entering_the_disc_gives_a_finite_push(pos):
    # at the edge (rho = 0), inside, and at the very centre: clamped at the floor, no division by zero
    f = mapf(pos)
    assert np.all(np.isfinite(f))
    expected = 0.01 * (1 / 0.05 - 1 / 5.0) / 0.05**2
    if pos != [0.0, 0.0]:
        assert math.isclose(np.hypot(*f), expected, rel_tol=1e-12)
    assert np.all(np.isfinite(vapf(pos, [1.0, 0.0])))


def test_that_unperceived_obstacles_do_not_push():
    assert np.all(mapf([3.0, 0.0], perceived=np.array([False])) == 0.0)


def test_that_vapf_slides_towards_the_gradient_side():
    # agent west of the disc, gradient pointing north-east: radial push west, tangent towards north
    f_radial_only = vapf([-3.0, 0.0], [0.0, 0.0], k_vir=0.0)
    f = vapf([-3.0, 0.0], [0.3, 1.0])
    rho = 1.0
    assert math.isclose(f_radial_only[0], -1.0 * (1 - rho / 5.0) / rho**2, rel_tol=1e-12)
    tangential = f - f_radial_only
    assert math.isclose(np.hypot(*tangential), 2.0 * (1 / rho - 1 / 5.0), rel_tol=1e-12)
    assert tangential[1] > 0 and abs(tangential[0]) < 1e-12  # along +y, the side of the gradient
    # a gradient pointing south flips the side
    assert (vapf([-3.0, 0.0], [0.3, -1.0]) - f_radial_only)[1] < 0


def test_that_a_vapf_tie_turns_counter_clockwise():
    # gradient exactly radial: g . t_hat = 0; counter-clockwise turn of (-1, 0) is (0, -1)
    f = vapf([-3.0, 0.0], [1.0, 0.0]) - vapf([-3.0, 0.0], [1.0, 0.0], k_vir=0.0)
    assert f[1] < 0 and abs(f[0]) < 1e-12


def test_that_agent_repulsion_follows_model_md():
    # two agents 1.5 m apart, radius 0.25: rho = 1.0, rho0 = 2
    f = agent_repulsion(np.array([0.0, 0.0]), np.array([[1.5, 0.0], [9.0, 9.0]]), np.array([True, True]), 2.0, 2.0, 0.25, 0.05)
    assert math.isclose(f[0], -2.0 * (1 / 1.0 - 1 / 2.0) / 1.0, rel_tol=1e-12) and f[1] == 0.0
