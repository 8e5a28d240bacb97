"""Run figures: seeking-time detection, distances, collisions, formation error."""

import numpy as np

from mass_fleet.core.metrics import MetricsAccumulator


def accumulate(positions, t, source, stop_at_capture=True, obstacles=((10.0, 0.0, 1.0),)):
    n = positions.shape[1]
    offsets = np.zeros((n, 2))
    offsets[1:, 1] = np.arange(1, n) * 2.0
    acc = MetricsAccumulator(1, n, tuple(f"O{k + 1}" for k in range(len(obstacles))), offsets, 1.0, stop_at_capture)
    oc = np.array([[o[0], o[1]] for o in obstacles])
    acc.observe(t, positions, np.zeros_like(positions), source, np.repeat(oc[None], len(t), axis=0),
                np.array([o[2] for o in obstacles]), np.ones(len(t)))
    return acc.figures()


def line_run(speed=1.0, steps=200, dt=0.1, n=2):
    t = np.arange(steps) * dt
    pos = np.zeros((steps, n, 2))
    pos[:, :, 0] = (speed * t)[:, None]
    pos[:, 1:, 1] = np.arange(1, n) * 2.0
    return t, pos


def test_that_the_seeking_time_is_the_first_sample_within_the_capture_radius():
    t, pos = line_run()
    source = np.tile([15.0, 0.0], (len(t), 1))
    f = accumulate(pos, t, source, obstacles=())
    assert f.reached and abs(f.seeking_time_s - 14.0) < 1e-9  # x = 14 is 1 m from the source
    assert abs(f.duration_s - 14.0) < 1e-9  # stopped at capture


def test_that_a_run_that_never_gets_close_reports_no_seeking_time():
    t, pos = line_run(steps=50)
    f = accumulate(pos, t, np.tile([100.0, 0.0], (len(t), 1)), obstacles=())
    assert not f.reached and f.seeking_time_s is None
    assert abs(f.duration_s - 4.9) < 1e-9


def test_that_crossing_an_obstacle_is_a_collision_with_its_first_contact_time():
    # agent 1 drives through a radius-1 disc centred at x = 10: contact at x = 9
    t, pos = line_run(n=2)
    f = accumulate(pos, t, np.tile([100.0, 0.0], (len(t), 1)))
    assert f.collisions == [{"agent": 1, "obstacle": "O1", "t_s": f.collisions[0]["t_s"]}]
    assert abs(f.collisions[0]["t_s"] - 9.0) < 1e-9
    assert f.obstacles[0].leader_min_edge_distance_m == -1.0
    assert f.obstacles[0].closest_agent == 1
    assert abs(f.min_inter_agent_distance_m - 2.0) < 1e-12
    assert f.formation_rms_final_m < 1e-12  # follower sits exactly at its offset
