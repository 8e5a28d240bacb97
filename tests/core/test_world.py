"""Source motion and scaling (Eq. 1-4) and moving obstacles, at given times."""

import math

import numpy as np

from helpers import assert_vec_close, scenario_text
from mass_fleet.config import build, parse_scenario


def field(extra_source: str = "", base: str = "static_mapf"):
    text = scenario_text(base)
    if extra_source:
        text = text.replace("  sinusoid: {amplitude_m: 0.0, omega_rad_s: 0.0}\n  scaling: {period_s: 0.0, factors: [1.0]}   # Eq. 4; period 0 = off\n", extra_source)
    return build.source_field(parse_scenario(text))


def test_that_the_source_moves_linearly_then_stops_at_its_end():
    f = field()
    direction = np.array([10.0, -25.0]) / math.hypot(10.0, -25.0)
    assert_vec_close(f.centre(0.0), [65.0, 20.0], atol=1e-12)
    assert_vec_close(f.centre(10.0), np.array([65.0, 20.0]) + 8.0 * direction, atol=1e-12)
    stop = math.hypot(10.0, -25.0) / 0.8  # 33.66 s
    assert_vec_close(f.centre(stop + 5.0), [75.0, -5.0], atol=1e-12)
    assert_vec_close(f.centre(200.0), [75.0, -5.0], atol=1e-12)


def test_that_the_sinusoid_runs_along_the_left_normal_and_freezes_at_the_end():
    f = field("  sinusoid: {amplitude_m: 2.0, omega_rad_s: 0.5}\n  scaling: {period_s: 0.0, factors: [1.0]}\n")
    d = np.array([10.0, -25.0]) / math.hypot(10.0, -25.0)
    left = np.array([-d[1], d[0]])
    t = math.pi  # sin(0.5 pi) = 1
    assert_vec_close(f.centre(t), np.array([65.0, 20.0]) + 0.8 * t * d + 2.0 * left, atol=1e-12)
    stop = math.hypot(10.0, -25.0) / 0.8
    frozen = np.array([75.0, -5.0]) + 2.0 * math.sin(0.5 * stop) * left
    assert_vec_close(f.centre(stop + 1.0), frozen, atol=1e-12)
    assert_vec_close(f.centre(stop + 50.0), frozen, atol=1e-12)


def test_that_widths_scale_once_per_completed_period_cycling_the_factors():
    f = field("  sinusoid: {amplitude_m: 0.0, omega_rad_s: 0.0}\n  scaling: {period_s: 10.0, factors: [1.05, 0.95]}\n")
    w0 = np.array([[20.0, 20.0], [70.0, 70.0]])
    assert_vec_close(f.widths(9.99), w0, atol=1e-12)
    assert_vec_close(f.widths(10.0), 1.05 * w0, atol=1e-12)  # first factor at t = t_s
    assert_vec_close(f.widths(25.0), 1.05 * 0.95 * w0, atol=1e-12)
    assert_vec_close(f.widths(30.0), 1.05 * 0.95 * 1.05 * w0, atol=1e-12)


def test_that_the_field_has_its_peak_at_the_centre():
    f = field()
    c = f.centre(12.0)
    assert math.isclose(float(f.value(c, 12.0)), 65.0, rel_tol=1e-12)
    assert float(f.value(c + [1.0, 0.0], 12.0)) < 65.0


def test_that_a_moving_obstacle_stops_at_its_end_point():
    obs = build.obstacles(parse_scenario(scenario_text("shrink_move_mapf")))
    assert_vec_close(obs.centres(10.0)[2], [52.0, -7.0], atol=1e-12)
    assert_vec_close(obs.centres(50.0)[2], [52.0, 9.0], atol=1e-12)  # reached at t = 50 s
    assert_vec_close(obs.centres(80.0)[2], [52.0, 9.0], atol=1e-12)
    assert_vec_close(obs.centres(80.0)[0], [30.0, -4.8], atol=1e-12)
