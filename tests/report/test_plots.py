"""Run plots: pure distance helpers checked by hand, the drawn maps read back from matplotlib's
objects and renderer (north-up, labels clear of the source mark), the files checked with Pillow."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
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


def _trajectory(source_y_m: float = 0.0, source_x_m: float = 40.0) -> Trajectory:
    """Agents at (2t, 0), (2t, 2), (2t, -2) for t in [0, 20] s (north, east: flying north); the
    source fixed at (source_x_m, source_y_m); 'Fixed' at (20, 6); 'Mover' from (30, -10) east at 0.4 m/s."""
    t = np.linspace(0.0, 20.0, 201)
    pos = np.stack([np.stack([2.0 * t, np.full_like(t, y)], axis=-1) for y in (0.0, 2.0, -2.0)], axis=1)
    vel = np.zeros_like(pos)
    vel[..., 0] = 2.0
    mover = np.stack([np.full_like(t, 30.0), -10.0 + 0.4 * t], axis=-1)
    fixed = np.broadcast_to([20.0, 6.0], mover.shape)
    return Trajectory(
        t_s=t, positions_m=pos, velocities_m_s=vel, scale=np.where(t < 10, 1.0, 0.5),
        source_centres_m=np.broadcast_to([source_x_m, source_y_m], (t.size, 2)).copy(),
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
    assert plots.snapshot_indices(tr.t_s[:191], 10.0).tolist() == [0, 100, 190]  # 19 s: 10 s kept
    assert plots.snapshot_indices(tr.t_s[:105], 10.0).tolist() == [0, 104]  # 10.4 s: 10 s would hide it


def test_that_a_long_run_draws_a_bounded_number_of_formations() -> None:
    # up to 300 s every 10 s; a longer run every multiple of 10 s that keeps to 30 snapshots
    assert plots.snapshot_period_s(np.arange(0, 61.12, 0.01)) == 10.0
    assert plots.snapshot_period_s(np.array([0.0, 300.0])) == 10.0
    assert plots.snapshot_period_s(np.array([0.0, 300.5])) == 20.0
    t = np.linspace(0.0, 20000.0, 10001)
    every = plots.snapshot_period_s(t)
    assert every == 670.0
    assert len(plots.snapshot_indices(t, every)) <= plots.MAX_SNAPSHOTS + 1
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
    title = ax.get_title()
    assert "synthetic_line" in title and "MAPF" in title and "19.50 s" in title
    lines = {line.get_label(): line for line in ax.get_lines()}
    assert lines["agent #1 (leader)"].get_linewidth() > lines["agent #2"].get_linewidth()
    unreached = plots.trajectories_figure(scenario, _trajectory(source_y_m=30.0)).axes[0].get_title()
    assert "not reached" in unreached


def _assert_north_up(ax) -> None:
    """Labels say east across, north up; equal scale; and on screen (the renderer's transform, so
    an inverted axis would show) east goes right and north goes up."""
    assert ax.get_xlabel().startswith("east [m]") and ax.get_ylabel().startswith("north [m]")
    assert ax.get_aspect() == 1.0
    origin, east, north = ax.transData.transform([[0.0, 0.0], [10.0, 0.0], [0.0, 10.0]])
    assert east[0] > origin[0] and east[1] == pytest.approx(origin[1])
    assert north[1] > origin[1] and north[0] == pytest.approx(origin[0])


def test_that_the_trajectories_map_is_north_up(scenario):
    # given agents flying north along east = 0, 2, -2 past 'Fixed' at north 20, east 6
    tr = _trajectory()
    fig = plots.trajectories_figure(scenario, tr, seeking_time_s=19.5)
    FigureCanvasAgg(fig).draw()
    ax = fig.axes[0]
    # then the axes are a north-up map
    _assert_north_up(ax)
    # and each known north/east point is drawn at x = east, y = north
    lines = {line.get_label(): line for line in ax.get_lines()}
    for label, east_m in (("agent #1 (leader)", 0.0), ("agent #2", 2.0), ("agent #3", -2.0)):
        np.testing.assert_allclose(lines[label].get_xdata(), east_m)
        np.testing.assert_allclose(lines[label].get_ydata(), 2.0 * tr.t_s)
    names = {t.get_text(): t.get_position() for t in ax.texts}
    assert names["Fixed"] == (6.0, 20.0)
    assert names["Mover"] == pytest.approx((-2.0, 30.0))  # its final position
    np.testing.assert_allclose(lines["source end"].get_xydata(), [[0.0, 40.0]])


@pytest.mark.parametrize("source_ne", [(40.0, 0.0), (39.1, 0.0), (40.0, 0.9), (40.9, -0.3), (37.5, 0.5)],
                         ids=["on the leader", "south of it", "east of it", "north-west of it", "2.5 m short"])
def test_that_the_final_time_label_keeps_clear_of_the_source_mark(scenario, source_ne):
    # given a run that ends with the leader at (40, 0), near the source's end (within the capture
    # radius, or short of it)
    tr = _trajectory(source_x_m=source_ne[0], source_y_m=source_ne[1])
    fig = plots.trajectories_figure(scenario, tr, seeking_time_s=20.0)
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    renderer = canvas.get_renderer()
    ax = fig.axes[0]
    # when the final formation's time label and the source's marks are measured as drawn
    (label,) = [t for t in ax.texts if t.get_text() == "20 s"]
    (star,) = [line for line in ax.get_lines() if line.get_label() == "source end"]
    (circle,) = [p for p in ax.patches if str(p.get_label()).startswith("capture radius")]
    text_box = label.get_window_extent(renderer)
    # then neither the star nor the capture circle's box touches the label
    assert text_box.width > 0 and text_box.height > 0
    assert not text_box.overlaps(star.get_window_extent(renderer)), (text_box, star.get_window_extent(renderer))
    assert not text_box.overlaps(circle.get_window_extent(renderer))
    # and the label still sits by its formation: centred on the leader's east, a few metres under it
    x_m, y_m = ax.transData.inverted().transform([(text_box.x0 + text_box.x1) / 2, text_box.y1])
    assert x_m == pytest.approx(0.0, abs=0.05) and 40.0 - 6.0 < y_m < 40.0


def test_that_no_label_of_a_canonical_map_overlaps_another_or_the_source_mark():
    # given shrink_move_mapf as simulated: formations every 10 s, a moving obstacle with its
    # earlier positions, the run ending on the source
    from itertools import combinations

    from helpers import SCENARIOS

    from mass_fleet.config.loader import load_scenario
    from mass_fleet.sim.simulator import simulate

    scenario = load_scenario(SCENARIOS / "shrink_move_mapf.yaml")
    batch = simulate(scenario, record=True)
    fig = plots.trajectories_figure(scenario, batch.trajectory, batch.figures[0].seeking_time_s)
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    renderer = canvas.get_renderer()
    ax = fig.axes[0]
    # when every text drawn on the map is measured (the arrow's empty annotation is no label)
    boxes = [(t.get_text(), t.get_window_extent(renderer)) for t in ax.texts if t.get_text()]
    assert {"O1", "O2", "O3", "0 s", "15 s", "50 s", "61 s"} <= {text for text, _ in boxes}
    # then no two overlap, and none covers the source's end
    assert [(a, b) for (a, box_a), (b, box_b) in combinations(boxes, 2) if box_a.overlaps(box_b)] == []
    (star,) = [line for line in ax.get_lines() if line.get_label() == "source end"]
    assert [text for text, box in boxes if box.overlaps(star.get_window_extent(renderer))] == []


def test_that_a_moving_obstacles_earlier_positions_keep_a_radius_apart():
    centres = np.stack([np.full(101, 52.0), np.minimum(-11.0 + 0.4 * np.arange(101), 9.0)], axis=-1)
    kept = plots.earlier_positions(centres, radius_m=4.0)
    np.testing.assert_array_equal(kept, [0, 25])  # at 50 and 75 it has already stopped at its end
    assert plots.earlier_positions(np.zeros((10, 2)), radius_m=1.0).size == 0


def test_that_time_labels_hang_under_their_formation_unless_the_source_marks_are_in_the_way():
    formation = np.array([[30.0, 1.0], [28.0, 3.0], [31.0, -1.0]])  # north, east; leader first
    under_formation = [1.0, 28.0]  # the leader's east, the lowest agent's north

    def anchor(source_ne):
        return plots.time_label_anchor(formation, np.array(source_ne), keep_out_m=1.0, reach_m=3.0)

    np.testing.assert_allclose(anchor([60.0, 1.0]), under_formation)  # far north
    np.testing.assert_allclose(anchor([20.0, 1.0]), under_formation)  # south, below the label's reach
    np.testing.assert_allclose(anchor([27.0, 6.0]), under_formation)  # beside it, east of the label
    np.testing.assert_allclose(anchor([28.5, 1.5]), [1.0, 27.5])  # on the formation: under the circle
    np.testing.assert_allclose(anchor([26.0, 3.0]), [1.0, 25.0])  # just under it, where the label would be
    np.testing.assert_allclose(anchor([29.5, -0.5]), under_formation)  # its marks end above the label
    np.testing.assert_allclose(plots.map_xy([[1.0, 2.0], [3.0, 4.0]]), [[2.0, 1.0], [4.0, 3.0]])


def test_that_the_animation_map_is_north_up(scenario):
    tr = _trajectory()
    scene = plots.RunAnimation(scenario, tr)
    _assert_north_up(scene.ax)
    scene.show(100)  # t = 10 s
    np.testing.assert_allclose(scene.dots.get_offsets(), [[0.0, 20.0], [2.0, 20.0], [-2.0, 20.0]])
    np.testing.assert_allclose(scene.discs[1].get_center(), [-6.0, 30.0])  # Mover at north 30, east -10 + 4
    np.testing.assert_allclose(np.ravel(scene.source.get_data()), [0.0, 40.0])
    assert scene.frame().size == tuple(int(v) for v in scene.canvas.get_width_height())
    # the clock is drawn above the map, so it never covers the run's end (at the top of a north-up map)
    scene.show(len(tr.t_s) - 1)
    scene.frame()
    renderer = scene.canvas.get_renderer()
    clock = scene.clock.get_window_extent(renderer)
    assert scene.clock.get_text().startswith("t =  20.0 s")
    assert clock.y0 >= scene.ax.get_window_extent(renderer).y1
    assert not clock.overlaps(scene.source.get_window_extent(renderer))
    assert not clock.overlaps(scene.ax.title.get_window_extent(renderer))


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
