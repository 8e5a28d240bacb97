"""Run plots: pure distance helpers checked by hand, and the PNG/GIF files checked with Pillow."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from mass_fleet.config import parse_scenario
from mass_fleet.report import plots
from mass_fleet.sim.simulator import Trajectory

SCENARIO_YAML = """
name: synthetic_line
description: three agents in a line past one fixed and one moving obstacle
run: {dt_s: 0.1, control_rate_hz: 10, duration_s: 20, stop_at_capture: true, capture_radius_m: 1.05, seed: 0}
source:
  gaussians:
    - {amplitude: 20.0, sigma_x_m: 20.0, sigma_y_m: 20.0}
  start_m: [40.0, 0.0]
  speed_m_s: 0.0
obstacles:
  - {name: Fixed, centre_m: [20.0, 6.0], radius_m: 2.0}
  - {name: Mover, centre_m: [30.0, -10.0], radius_m: 1.5, velocity_m_s: [0.0, 0.4], end_m: [30.0, -2.0]}
fleet:
  formation_m: [[0.0, 0.0], [0.0, 2.0], [0.0, -2.0]]
  start_m: [0.0, 0.0]
  edges: [[1, 2], [1, 3], [2, 3]]
control:
  gains: {k_F: 0.5, k_v: 6.0, k_rep: 0.01, k_r: 1.0, gamma: 0.5, beta: 1.0}
  avoidance: {method: mapf}
  shrink: {zeta: 0.5}
"""
RADII = np.array([2.0, 1.5])


def _trajectory(source_y_m: float = 0.0) -> Trajectory:
    """Agents at (2t, 0), (2t, 2), (2t, -2) for t in [0, 20] s; 'Mover' goes north-to-east at 0.4 m/s."""
    t = np.linspace(0.0, 20.0, 201)
    pos = np.stack([np.stack([2.0 * t, np.full_like(t, y)], axis=-1) for y in (0.0, 2.0, -2.0)], axis=1)
    vel = np.zeros_like(pos)
    vel[..., 0] = 2.0
    mover = np.stack([np.full_like(t, 30.0), -10.0 + 0.4 * t], axis=-1)
    fixed = np.broadcast_to([20.0, 6.0], mover.shape)
    return Trajectory(
        t_s=t, positions_m=pos, velocities_m_s=vel, scale=np.where(t < 10, 1.0, 0.5),
        source_centres_m=np.broadcast_to([40.0, source_y_m], (t.size, 2)).copy(),
        obstacle_centres_m=np.stack([fixed, mover], axis=1),
    )


@pytest.fixture(scope="module")
def scenario():
    return parse_scenario(SCENARIO_YAML)


def _expected_leader_distance(t: float, k: int) -> float:
    """Agent 1 at (2t, 0); edge distance written out for each obstacle."""
    if k == 0:
        return math.hypot(2.0 * t - 20.0, 0.0 - 6.0) - 2.0
    return math.hypot(2.0 * t - 30.0, 0.0 - (-10.0 + 0.4 * t)) - 1.5


def test_leader_edge_distances_match_hand_computation():
    tr = _trajectory()
    d = plots.leader_edge_distances(tr, RADII)
    assert d.shape == (201, 2)
    assert d[100, 0] == pytest.approx(4.0)  # t = 10: (20, 0) is 6 m from the centre, radius 2
    expected = [[_expected_leader_distance(t, k) for k in range(2)] for t in tr.t_s]
    np.testing.assert_allclose(d, expected, atol=1e-12)


def test_fleet_min_edge_distance_takes_the_closest_agent():
    tr = _trajectory()
    d = plots.fleet_min_edge_distances(tr, RADII)
    assert d[100] == pytest.approx(2.0)  # t = 10: agent 2 at (20, 2) is 4 m from Fixed's centre
    assert np.all(d <= plots.leader_edge_distances(tr, RADII).min(axis=1) + 1e-12)


def test_seeking_time_is_first_sample_inside_capture_radius():
    assert plots.seeking_time(_trajectory(), 1.05) == pytest.approx(19.5)  # 40 - 2t <= 1.05
    assert plots.seeking_time(_trajectory(source_y_m=30.0), 1.05) is None


def test_moving_obstacles_and_sampling_indices():
    tr = _trajectory()
    assert plots.moving_obstacles(tr).tolist() == [False, True]
    assert plots.snapshot_indices(tr.t_s, 10.0).tolist() == [0, 100, 200]
    frames = plots.frame_indices(6000, 150)
    assert len(frames) == 150 and frames[0] == 0 and frames[-1] == 5999
    assert plots.frame_indices(20, 150).tolist() == list(range(20))


def test_distances_figure_plots_the_hand_computed_distances(scenario):
    tr = _trajectory()
    fig = plots.distances_figure(scenario, tr, seeking_time_s=19.5)
    top = fig.axes[0]
    lines = {line.get_label(): line for line in top.get_lines()}
    assert {"Fixed", "Mover", "collision"} <= set(lines)
    for k, name in enumerate(["Fixed", "Mover"]):
        np.testing.assert_allclose(lines[name].get_xdata(), tr.t_s)
        np.testing.assert_allclose(lines[name].get_ydata(), [_expected_leader_distance(t, k) for t in tr.t_s])
    assert np.all(np.asarray(lines["collision"].get_ydata()) == 0.0)
    scale_lines = [line for line in fig.axes[1].get_lines() if line.get_label() == "formation scale"]
    np.testing.assert_allclose(scale_lines[0].get_ydata(), tr.scale)


def test_trajectories_figure_labels_axes_and_title(scenario):
    fig = plots.trajectories_figure(scenario, _trajectory(), seeking_time_s=19.5)
    ax = fig.axes[0]
    assert "north" in ax.get_xlabel() and "east" in ax.get_ylabel()
    assert ax.get_aspect() == 1.0
    title = ax.get_title()
    assert "synthetic_line" in title and "MAPF" in title and "19.50 s" in title
    lines = {line.get_label(): line for line in ax.get_lines()}
    leader = lines["agent #1 (leader)"]
    np.testing.assert_allclose(leader.get_xdata(), 2.0 * _trajectory().t_s)  # x = north is horizontal
    assert leader.get_linewidth() > lines["agent #2"].get_linewidth()
    unreached = plots.trajectories_figure(scenario, _trajectory(source_y_m=30.0)).axes[0].get_title()
    assert "not reached" in unreached


def _assert_png(path: Path) -> None:
    with Image.open(path) as im:
        assert im.format == "PNG"
        assert im.width > 400 and im.height > 300


def test_write_run_plots_writes_valid_pngs(scenario, tmp_path):
    out = tmp_path / "nested" / "run"
    paths = plots.write_run_plots(scenario, _trajectory(), out)
    assert paths == [out / "trajectories.png", out / "distances.png"]
    for path in paths:
        _assert_png(path)
    assert not (out / "run.gif").exists()


def test_write_run_plots_animates_a_bounded_gif(scenario, tmp_path):
    paths = plots.write_run_plots(scenario, _trajectory(), tmp_path, animate=True)
    assert paths[-1] == tmp_path / "run.gif"
    with Image.open(paths[-1]) as gif:
        assert gif.format == "GIF"
        assert 1 < gif.n_frames <= 150
        gif.seek(0)
        first = np.asarray(gif.convert("RGB"))
        gif.seek(gif.n_frames - 1)
        last = np.asarray(gif.convert("RGB"))
    assert not np.array_equal(first, last)  # the agents moved
