"""Run plots in the style of the paper: trajectories (Figs. 3, 5, 7, ...), obstacle distances
(Figs. 4, 6, 8, ...) and an optional GIF of the run.

Maps (trajectories.png, run.gif) are north-up, as QGroundControl and Flight Review draw them: east to the right, north up, equal scale on both axes, metres. The scenario's and the
trajectory's points are ``[x, y] = [north, east]`` (the paper's plane), so every map point goes
through :func:`map_xy` on its way to the axes; drawing them as ``[x, y]`` directly would give the
mirror image. Only ``matplotlib.figure.Figure`` is used (Agg rendering, no pyplot), so there is no
global state and it is safe to call from worker threads or headless machines.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.axes import Axes
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.patches import Circle
from PIL import Image

from mass_fleet.config.models import Scenario
from mass_fleet.sim.simulator import Trajectory

SNAPSHOT_EVERY_S = 10.0
MAX_SNAPSHOTS = 30
"""A longer run draws its formation every multiple of SNAPSHOT_EVERY_S that keeps to this many."""
MAX_GIF_FRAMES = 150
GIF_FPS = 10
TAIL_S = 3.0
_OBSTACLE_COLOUR = "0.45"
_SOURCE_COLOUR = "tab:red"
EAST_LABEL = "east [m] (scenario y)"
NORTH_LABEL = "north [m] (scenario x)"
TIME_LABEL_GAP_PT = 8.0
"""Gap between a formation's time label and what it hangs under."""
TIME_LABEL_REACH_PT = 24.0
"""How far a time label reaches below its anchor (gap and text) and to either side (half its width):
7 pt text of up to four characters, with margin."""
SOURCE_MARK_PT = 12.0
"""Size of the star on the source's end."""


# --- pure helpers (tested numerically) ---------------------------------------------------------

def map_xy(points_ne: np.ndarray) -> np.ndarray:
    """``(..., 2)`` north/east points (the scenario's ``[x, y]``) as map x/y: east, north."""
    return np.asarray(points_ne, dtype=float)[..., ::-1]


def time_label_anchor(formation_ne: np.ndarray, source_end_ne: np.ndarray, keep_out_m: float,
                      reach_m: float) -> np.ndarray:
    """Map x/y (east, north) of the point a formation's time label hangs under, centred.

    Parameters
    ----------
    formation_ne : (N, 2) north/east of the formation's agents, the leader first
    source_end_ne : (2,) north/east of the source's end, drawn with a star and the capture circle
    keep_out_m : half the size of those marks (the capture radius, or half the star if larger)
    reach_m : how far the label reaches below its anchor and to either side, in metres at the
        map's scale

    Returns
    -------
    The point under the formation's southernmost agent, on the leader's east; or, when a label
    there would touch the source's marks (the end of a run that reached the source), the point
    under those marks, so the label never covers them.
    """
    pts = map_xy(formation_ne)
    end = map_xy(source_end_ne)
    anchor = np.array([pts[0, 0], pts[:, 1].min()])
    beside = abs(end[0] - anchor[0]) < keep_out_m + reach_m
    in_rows = end[1] - keep_out_m < anchor[1] and end[1] + keep_out_m > anchor[1] - reach_m
    if beside and in_rows:
        anchor[1] = end[1] - keep_out_m
    return anchor


def leader_edge_distances(trajectory: Trajectory, radii: np.ndarray) -> np.ndarray:
    """(T, M) edge distance ``|r_1 - c_o(t)| - R_o`` of agent 1 to each obstacle: the paper's Fig. 4."""
    gap = trajectory.positions_m[:, 0, None, :] - trajectory.obstacle_centres_m
    return np.linalg.norm(gap, axis=-1) - np.asarray(radii, dtype=float)[None, :]


def fleet_min_edge_distances(trajectory: Trajectory, radii: np.ndarray) -> np.ndarray:
    """(T,) smallest edge distance over all agents and obstacles: shows how close any agent came."""
    if trajectory.obstacle_centres_m.shape[1] == 0:
        return np.full(trajectory.t_s.shape, np.inf)
    gap = trajectory.positions_m[:, :, None, :] - trajectory.obstacle_centres_m[:, None, :, :]
    edge = np.linalg.norm(gap, axis=-1) - np.asarray(radii, dtype=float)[None, None, :]
    return edge.min(axis=(1, 2))


def seeking_time(trajectory: Trajectory, capture_radius_m: float) -> float | None:
    """First time agent 1 is within the capture radius of the source centre, or None if never."""
    miss = np.linalg.norm(trajectory.positions_m[:, 0, :] - trajectory.source_centres_m, axis=-1)
    hits = np.flatnonzero(miss <= capture_radius_m)
    return float(trajectory.t_s[hits[0]]) if hits.size else None


def moving_obstacles(trajectory: Trajectory) -> np.ndarray:
    """(M,) bool: which obstacles changed position during the run (drawn with history and arrow)."""
    c = trajectory.obstacle_centres_m
    return np.ptp(c, axis=0).max(axis=-1) > 1e-9 if c.shape[0] else np.zeros(c.shape[1], bool)


def snapshot_period_s(t_s: np.ndarray) -> float:
    """SNAPSHOT_EVERY_S, or the smallest multiple of it that gives at most MAX_SNAPSHOTS snapshots."""
    span = float(t_s[-1] - t_s[0]) if len(t_s) else 0.0
    return SNAPSHOT_EVERY_S * max(1, math.ceil(span / (SNAPSHOT_EVERY_S * MAX_SNAPSHOTS) - 1e-9))


def snapshot_indices(t_s: np.ndarray, every_s: float = SNAPSHOT_EVERY_S) -> np.ndarray:
    """Sample indices at 0, every_s, 2*every_s, ... and the last sample (formation snapshots).

    A mark less than half a period before the last sample is left out: the two formations would
    be drawn, and their times written, on top of each other.
    """
    marks = np.arange(t_s[0], t_s[-1], every_s)
    marks = marks[(marks == t_s[0]) | (marks <= t_s[-1] - every_s / 2)]
    idx = np.searchsorted(t_s, marks)
    return np.unique(np.append(idx, len(t_s) - 1))


def earlier_positions(centres: np.ndarray, radius_m: float, count: int = 4) -> np.ndarray:
    """Indices of up to ``count`` evenly spaced earlier samples of a moving obstacle's centres
    ``(T, 2)``, drawn faintly with their times: those less than a radius from the final position,
    or from the one kept before, are left out (their time would sit on its name or on each other)."""
    kept: list[int] = []
    for i in np.linspace(0, len(centres) - 1, count + 1).astype(int)[:-1]:
        others = [centres[-1]] + [centres[j] for j in kept[-1:]]
        if all(np.linalg.norm(centres[i] - c) >= radius_m for c in others):
            kept.append(int(i))
    return np.array(kept, dtype=int)


def frame_indices(n_samples: int, max_frames: int = MAX_GIF_FRAMES) -> np.ndarray:
    """Evenly spaced sample indices, first and last included, at most max_frames of them."""
    return np.unique(np.linspace(0, n_samples - 1, min(max_frames, n_samples)).round().astype(int))


def _plot_limits(scenario: Scenario, trajectory: Trajectory, margin_m: float = 5.0) -> tuple:
    """Map limits (east, north) that show agents, source and whole obstacles, shared by PNG and GIF."""
    radii = np.array([o.radius_m for o in scenario.obstacles], dtype=float)
    pts = [trajectory.positions_m.reshape(-1, 2), trajectory.source_centres_m]
    if radii.size:
        c = trajectory.obstacle_centres_m
        pts += [(c - radii[None, :, None]).reshape(-1, 2), (c + radii[None, :, None]).reshape(-1, 2)]
    allp = map_xy(np.concatenate(pts))
    lo, hi = allp.min(axis=0) - margin_m, allp.max(axis=0) + margin_m
    return (lo[0], hi[0]), (lo[1], hi[1])


def _inch_per_m(xlim: tuple, ylim: tuple, axes_in: tuple[float, float]) -> float:
    """Scale of the largest equal-aspect map of these limits that fits in ``axes_in`` (width, height)."""
    return min(axes_in[0] / (xlim[1] - xlim[0]), axes_in[1] / (ylim[1] - ylim[0]))


def _figsize(xlim: tuple, ylim: tuple, axes_in: tuple[float, float], extra_in: tuple[float, float]) -> tuple[float, float]:
    """Figure size whose equal-aspect map fills it: the map as large as fits in ``axes_in``,
    plus ``extra_in`` for legend, labels and title. No wide empty bands beside it."""
    inch_per_m = _inch_per_m(xlim, ylim, axes_in)
    return ((xlim[1] - xlim[0]) * inch_per_m + extra_in[0],
            float(max((ylim[1] - ylim[0]) * inch_per_m + extra_in[1], 3.0)))


def _map_axes(ax: Axes, xlim: tuple, ylim: tuple) -> None:
    """North-up map axes: east to the right, north up, metres, equal scale."""
    ax.set(xlim=xlim, ylim=ylim, xlabel=EAST_LABEL, ylabel=NORTH_LABEL, aspect="equal")
    ax.grid(True, lw=0.4, alpha=0.5)


def _edges0(scenario: Scenario) -> list[tuple[int, int]]:
    """Communication-graph edges as 0-based agent index pairs."""
    return [(a - 1, b - 1) for a, b in scenario.fleet.edges]


def _agent_colours(n: int) -> list:
    """Agent 1 black (the leader, drawn bold); followers from a qualitative palette."""
    from matplotlib import colormaps

    palette = colormaps["tab10"]
    return ["black"] + [palette(i % 10) for i in range(n - 1)]


def _method_label(scenario: Scenario) -> str:
    """'MAPF' / 'VAPF', plus the shrink factor when shrinking is on (zeta < 1)."""
    label = scenario.control.avoidance.method.upper()
    zeta = scenario.control.shrink.zeta
    return f"{label}, shrinking (zeta={zeta:g})" if zeta < 1 else label


# --- trajectories.png --------------------------------------------------------------------------

def _draw_obstacles(ax: Axes, scenario: Scenario, trajectory: Trajectory) -> None:
    """Filled discs at the final position; moving ones also faint at a few earlier times + arrow."""
    centres = map_xy(trajectory.obstacle_centres_m)
    for k, (obs, moving) in enumerate(zip(scenario.obstacles, moving_obstacles(trajectory))):
        end = centres[-1, k]
        if moving:
            for n, i in enumerate(earlier_positions(centres[:, k], obs.radius_m)):
                ax.add_patch(Circle(centres[i, k], obs.radius_m, color=_OBSTACLE_COLOUR, alpha=0.15, lw=0,
                                    label="moving obstacle, earlier" if n == 0 else None))
                ax.text(*centres[i, k], f"{trajectory.t_s[i]:.0f} s", ha="center", va="center",
                        fontsize=7, color="0.45")
            ax.annotate("", xy=end, xytext=centres[0, k],
                        arrowprops=dict(arrowstyle="->", color="0.2", lw=1.2))
        ax.add_patch(Circle(end, obs.radius_m, color=_OBSTACLE_COLOUR, alpha=0.6, lw=0,
                            label="obstacle (final position)" if k == 0 else None))
        ax.text(*end, obs.name, ha="center", va="center", fontsize=9, weight="bold", color="white")


def _draw_formations(ax: Axes, scenario: Scenario, trajectory: Trajectory, inch_per_m: float) -> None:
    """Thin graph edges and small dots of the whole formation every snapshot period (SNAPSHOT_EVERY_S
    seconds, more on a long run: :func:`snapshot_period_s`), each
    with its time centred under it (see :func:`time_label_anchor`). ``inch_per_m`` is the map's
    planned scale; the layout may shrink the map a little, hence the margin on the points-to-metres."""
    edges = _edges0(scenario)
    source_end = trajectory.source_centres_m[-1]
    m_per_pt = 1.25 / (72.0 * inch_per_m)
    keep_out_m = max(scenario.run.capture_radius_m, SOURCE_MARK_PT / 2 * m_per_pt)
    reach_m = TIME_LABEL_REACH_PT * m_per_pt
    every_s = snapshot_period_s(trajectory.t_s)
    for n, i in enumerate(snapshot_indices(trajectory.t_s, every_s)):
        p = map_xy(trajectory.positions_m[i])
        segs = [[p[a], p[b]] for a, b in edges]
        ax.add_collection(LineCollection(segs, colors="0.3", linewidths=0.6, alpha=0.8,
                                         label=f"formation every {every_s:g} s" if n == 0 else None))
        ax.plot(p[:, 0], p[:, 1], "o", ms=2.5, color="0.3", alpha=0.8)
        anchor = time_label_anchor(trajectory.positions_m[i], source_end, keep_out_m, reach_m)
        ax.annotate(f"{trajectory.t_s[i]:.0f} s", anchor, xytext=(0, -TIME_LABEL_GAP_PT), textcoords="offset points",
                    ha="center", va="top", fontsize=7, color="0.3",
                    bbox=dict(boxstyle="round,pad=0.15", fc="white", ec="none", alpha=0.7))


def _draw_source(ax: Axes, scenario: Scenario, trajectory: Trajectory) -> None:
    """Dashed source path, start (o) and end (*) marks, and the capture circle at the end."""
    s = map_xy(trajectory.source_centres_m)
    ax.plot(s[:, 0], s[:, 1], "--", color=_SOURCE_COLOUR, lw=1.5, label="source path")
    ax.plot(*s[0], "o", color=_SOURCE_COLOUR, mfc="none", ms=8, label="source start")
    ax.plot(*s[-1], "*", color=_SOURCE_COLOUR, ms=SOURCE_MARK_PT, label="source end")
    ax.add_patch(Circle(s[-1], scenario.run.capture_radius_m, fill=False, ec=_SOURCE_COLOUR,
                        ls=":", lw=1.2, label=f"capture radius {scenario.run.capture_radius_m:g} m"))


def trajectories_figure(scenario: Scenario, trajectory: Trajectory, seeking_time_s: float | None = None) -> Figure:
    """Fleet paths past the obstacles towards the moving source (the paper's Figs. 3, 5, 7)."""
    xlim, ylim = _plot_limits(scenario, trajectory)
    axes_in = (7.2, 7.5)
    fig = Figure(figsize=_figsize(xlim, ylim, axes_in, extra_in=(2.8, 1.4)), layout="constrained")
    ax = fig.add_subplot()
    _draw_obstacles(ax, scenario, trajectory)
    _draw_formations(ax, scenario, trajectory, _inch_per_m(xlim, ylim, axes_in))
    pos = map_xy(trajectory.positions_m)
    for i, colour in reversed(list(enumerate(_agent_colours(pos.shape[1])))):
        ax.plot(pos[:, i, 0], pos[:, i, 1], color=colour, lw=2.4 if i == 0 else 1.0,
                label=f"agent #{i + 1}" + (" (leader)" if i == 0 else ""), zorder=3 if i == 0 else 2)
    _draw_source(ax, scenario, trajectory)
    _map_axes(ax, xlim, ylim)
    reached = f"source reached at {seeking_time_s:.2f} s" if seeking_time_s is not None else "source not reached"
    ax.set_title(f"{scenario.name}: trajectories\n{_method_label(scenario)} - {reached}", fontsize=11)
    handles, labels = ax.get_legend_handles_labels()
    order = sorted(range(len(labels)), key=lambda j: (not labels[j].startswith("agent"), labels[j]))
    ax.legend([handles[j] for j in order], [labels[j] for j in order], loc="upper left",
              bbox_to_anchor=(1.01, 1.0), fontsize=8)
    return fig


# --- distances.png -----------------------------------------------------------------------------

def distances_figure(scenario: Scenario, trajectory: Trajectory, seeking_time_s: float | None = None) -> Figure:
    """Agent 1's edge distance to each obstacle (the paper's Figs. 4, 6, 8), then scale and fleet min."""
    radii = np.array([o.radius_m for o in scenario.obstacles], dtype=float)
    t = trajectory.t_s
    fig = Figure(figsize=(9, 7), layout="constrained")
    top, bottom = fig.subplots(2, 1, sharex=True, height_ratios=[2, 1])
    leader = leader_edge_distances(trajectory, radii)
    for k, obs in enumerate(scenario.obstacles):
        top.plot(t, leader[:, k], lw=1.5, label=obs.name)
    top.axhline(0.0, color="red", ls="--", lw=1.0, label="collision")
    top.set(ylabel="agent #1 edge distance [m]",
            title=f"{scenario.name}: distance between the obstacles and agent #1, {_method_label(scenario)}")
    bottom.plot(t, trajectory.scale, color="tab:purple", lw=1.5, label="formation scale")
    bottom.set(xlabel="time [s]", ylabel="formation scale [-]", ylim=(0, 1.1 * max(1.0, trajectory.scale.max())))
    twin = bottom.twinx()
    twin.plot(t, fleet_min_edge_distances(trajectory, radii), color="0.15", lw=1.2,
              label="fleet min edge distance")
    twin.axhline(0.0, color="red", ls="--", lw=1.0)
    twin.set_ylabel("fleet min edge distance [m]")
    for ax in (top, bottom):
        ax.grid(True, lw=0.4, alpha=0.5)
        if seeking_time_s is not None:
            ax.axvline(seeking_time_s, color="0.4", ls=":", lw=1.0,
                       label=f"source reached ({seeking_time_s:.2f} s)" if ax is top else None)
    top.legend(fontsize=8, loc="upper right")
    handles = bottom.get_legend_handles_labels()[0] + twin.get_legend_handles_labels()[0]
    bottom.legend(handles, [h.get_label() for h in handles], fontsize=8, loc="lower left")
    return fig


# --- run.gif -----------------------------------------------------------------------------------

class RunAnimation:
    """The GIF's north-up map: a static background rendered once, and the artists that move.

    :meth:`show` puts the moving artists at sample ``i``; :meth:`frame` draws them over the
    background (blitting) and returns the image. ``ax`` and the artists are there to be read back.
    """

    def __init__(self, scenario: Scenario, trajectory: Trajectory) -> None:
        self.trajectory = trajectory
        self.pos = map_xy(trajectory.positions_m)
        self.source_xy = map_xy(trajectory.source_centres_m)
        self.obstacle_xy = map_xy(trajectory.obstacle_centres_m)
        xlim, ylim = _plot_limits(scenario, trajectory)
        self.fig = Figure(figsize=_figsize(xlim, ylim, (5.6, 6.0), extra_in=(0.8, 1.1)), dpi=80,
                          layout="constrained")
        self.canvas = FigureCanvasAgg(self.fig)
        ax = self.ax = self.fig.add_subplot()
        _map_axes(ax, xlim, ylim)
        ax.set_title(f"{scenario.name}\n{_method_label(scenario)}", fontsize=9, pad=18)  # room for the clock
        ax.plot(*self.source_xy.T, "--", color=_SOURCE_COLOUR, lw=0.8, alpha=0.5)
        self.discs = [ax.add_patch(Circle(self.obstacle_xy[0, k], o.radius_m, color=_OBSTACLE_COLOUR, alpha=0.6, lw=0))
                      for k, o in enumerate(scenario.obstacles)]
        self.edges = ax.add_collection(LineCollection([], colors="0.5", linewidths=0.5))
        n = self.pos.shape[1]
        colours = _agent_colours(n)
        self.tails = [ax.plot([], [], color=c, lw=2.0 if i == 0 else 0.8)[0] for i, c in enumerate(colours)]
        self.dots = ax.scatter(self.pos[0, :, 0], self.pos[0, :, 1], c=colours, s=[30] + [14] * (n - 1), zorder=3)
        (self.source,) = ax.plot([], [], "*", color=_SOURCE_COLOUR, ms=SOURCE_MARK_PT)
        # above the map, under the title: a north-up run ends at the top, where a corner label would sit on it
        self.clock = ax.annotate("", (0.0, 1.0), xycoords="axes fraction", xytext=(0, 3), textcoords="offset points",
                                 va="bottom", fontsize=8, family="monospace")
        self.moving = [*self.discs, self.edges, *self.tails, self.dots, self.source, self.clock]
        for artist in self.moving:
            artist.set_animated(True)
        self.canvas.draw()  # static background only: animated artists are skipped
        self.background = self.canvas.copy_from_bbox(self.fig.bbox)
        t = trajectory.t_s
        self.tail_n = max(1, int(np.searchsorted(t, t[0] + TAIL_S)))
        self.edge_pairs = _edges0(scenario)

    def show(self, i: int) -> None:
        """Put obstacles, agents (with tails and graph edges), source and clock at sample ``i``."""
        pos = self.pos
        for k, disc in enumerate(self.discs):
            disc.set_center(self.obstacle_xy[i, k])
        lo = max(0, i - self.tail_n)
        for a, tail in enumerate(self.tails):
            tail.set_data(pos[lo:i + 1, a, 0], pos[lo:i + 1, a, 1])
        self.dots.set_offsets(pos[i])
        self.edges.set_segments([[pos[i, a], pos[i, b]] for a, b in self.edge_pairs])
        self.source.set_data([self.source_xy[i, 0]], [self.source_xy[i, 1]])
        self.clock.set_text(f"t = {self.trajectory.t_s[i]:5.1f} s  scale = {self.trajectory.scale[i]:.2f}")

    def frame(self) -> Image.Image:
        """The moving artists as they are now, drawn over the background."""
        self.canvas.restore_region(self.background)
        for artist in self.moving:
            self.ax.draw_artist(artist)
        return Image.fromarray(np.asarray(self.canvas.buffer_rgba())[..., :3].copy())


def animate_run(scenario: Scenario, trajectory: Trajectory, path: Path,
                max_frames: int = MAX_GIF_FRAMES, fps: int = GIF_FPS) -> Path:
    """GIF of agents (dots, short tails, graph edges), obstacles and source, looping.

    Frames are blitted (:class:`RunAnimation`): the static background (axes, ticks, source path)
    is rendered once and only the moving artists are redrawn per frame, which keeps a 150-frame
    GIF to a few seconds (``PillowWriter.grab_frame`` re-renders the whole figure twice per frame,
    ~10x slower). Pillow encodes the frames exactly as ``PillowWriter`` does.
    """
    scene = RunAnimation(scenario, trajectory)
    frames = []
    for i in frame_indices(len(trajectory.t_s), max_frames):
        scene.show(int(i))
        frames.append(scene.frame())
    frames[0].save(path, save_all=True, append_images=frames[1:], duration=int(1000 / fps), loop=0)
    return path


# --- entry point -------------------------------------------------------------------------------

def write_run_plots(scenario: Scenario, trajectory: Trajectory, out_dir: Path, animate: bool = False,
                    seeking_time_s: float | None = None) -> list[Path]:
    """Write out_dir/trajectories.png and out_dir/distances.png (and out_dir/run.gif if animate);
    return the paths. The seeking time is computed from the trajectory unless given."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    if seeking_time_s is None:
        seeking_time_s = seeking_time(trajectory, scenario.run.capture_radius_m)
    paths = []
    for name, build in (("trajectories.png", trajectories_figure), ("distances.png", distances_figure)):
        build(scenario, trajectory, seeking_time_s).savefig(out_dir / name, dpi=120)
        paths.append(out_dir / name)
    if animate:
        paths.append(animate_run(scenario, trajectory, out_dir / "run.gif"))
    return paths
