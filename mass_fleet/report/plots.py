"""Run plots in the style of the paper: trajectories (Figs. 3, 5, 7, ...), obstacle distances
(Figs. 4, 6, 8, ...) and an optional GIF of the run.

Plots use the paper's plane: x = north on the horizontal axis, y = east on the vertical one, metres.
Only ``matplotlib.figure.Figure`` is used (Agg rendering, no pyplot), so there is no global state
and it is safe to call from worker threads or headless machines.
"""

from __future__ import annotations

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
MAX_GIF_FRAMES = 150
GIF_FPS = 10
TAIL_S = 3.0
_OBSTACLE_COLOUR = "0.45"
_SOURCE_COLOUR = "tab:red"


# --- pure helpers (tested numerically) ---------------------------------------------------------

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


def snapshot_indices(t_s: np.ndarray, every_s: float = SNAPSHOT_EVERY_S) -> np.ndarray:
    """Sample indices at 0, every_s, 2*every_s, ... and the last sample (formation snapshots)."""
    marks = np.arange(t_s[0], t_s[-1], every_s)
    idx = np.searchsorted(t_s, marks)
    return np.unique(np.append(idx, len(t_s) - 1))


def frame_indices(n_samples: int, max_frames: int = MAX_GIF_FRAMES) -> np.ndarray:
    """Evenly spaced sample indices, first and last included, at most max_frames of them."""
    return np.unique(np.linspace(0, n_samples - 1, min(max_frames, n_samples)).round().astype(int))


def _plot_limits(scenario: Scenario, trajectory: Trajectory, margin_m: float = 5.0) -> tuple:
    """Axis limits that show agents, source and whole obstacles, shared by PNG and GIF."""
    radii = np.array([o.radius_m for o in scenario.obstacles], dtype=float)
    pts = [trajectory.positions_m.reshape(-1, 2), trajectory.source_centres_m]
    if radii.size:
        c = trajectory.obstacle_centres_m
        pts += [(c - radii[None, :, None]).reshape(-1, 2), (c + radii[None, :, None]).reshape(-1, 2)]
    allp = np.concatenate(pts)
    lo, hi = allp.min(axis=0) - margin_m, allp.max(axis=0) + margin_m
    return (lo[0], hi[0]), (lo[1], hi[1])


def _figsize(xlim: tuple, ylim: tuple, axes_width_in: float, extra_width_in: float) -> tuple[float, float]:
    """Figure size whose equal-aspect axes fill it: no wide empty bands above and below the map."""
    aspect = (ylim[1] - ylim[0]) / (xlim[1] - xlim[0])
    return axes_width_in + extra_width_in, float(np.clip(axes_width_in * aspect + 1.1, 3.0, 10.0))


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
    centres = trajectory.obstacle_centres_m
    for k, (obs, moving) in enumerate(zip(scenario.obstacles, moving_obstacles(trajectory))):
        end = centres[-1, k]
        if moving:
            for n, i in enumerate(np.linspace(0, len(centres) - 1, 5).astype(int)[:-1]):
                ax.add_patch(Circle(centres[i, k], obs.radius_m, color=_OBSTACLE_COLOUR, alpha=0.15, lw=0,
                                    label="moving obstacle, earlier" if n == 0 else None))
                ax.text(*centres[i, k], f"{trajectory.t_s[i]:.0f} s", ha="center", va="center",
                        fontsize=7, color="0.45")
            ax.annotate("", xy=end, xytext=centres[0, k],
                        arrowprops=dict(arrowstyle="->", color="0.2", lw=1.2))
        ax.add_patch(Circle(end, obs.radius_m, color=_OBSTACLE_COLOUR, alpha=0.6, lw=0,
                            label="obstacle (final position)" if k == 0 else None))
        ax.text(*end, obs.name, ha="center", va="center", fontsize=9, weight="bold", color="white")


def _draw_formations(ax: Axes, scenario: Scenario, trajectory: Trajectory) -> None:
    """Thin graph edges and small dots of the whole formation every SNAPSHOT_EVERY_S seconds."""
    edges = _edges0(scenario)
    for n, i in enumerate(snapshot_indices(trajectory.t_s)):
        p = trajectory.positions_m[i]
        segs = [[p[a], p[b]] for a, b in edges]
        ax.add_collection(LineCollection(segs, colors="0.3", linewidths=0.6, alpha=0.8,
                                         label=f"formation every {SNAPSHOT_EVERY_S:g} s" if n == 0 else None))
        ax.plot(p[:, 0], p[:, 1], "o", ms=2.5, color="0.3", alpha=0.8)
        ax.annotate(f"{trajectory.t_s[i]:.0f} s", p[0], xytext=(4, -10), textcoords="offset points",
                    fontsize=7, color="0.3")


def _draw_source(ax: Axes, scenario: Scenario, trajectory: Trajectory) -> None:
    """Dashed source path, start (o) and end (*) marks, and the capture circle at the end."""
    s = trajectory.source_centres_m
    ax.plot(s[:, 0], s[:, 1], "--", color=_SOURCE_COLOUR, lw=1.5, label="source path")
    ax.plot(*s[0], "o", color=_SOURCE_COLOUR, mfc="none", ms=8, label="source start")
    ax.plot(*s[-1], "*", color=_SOURCE_COLOUR, ms=12, label="source end")
    ax.add_patch(Circle(s[-1], scenario.run.capture_radius_m, fill=False, ec=_SOURCE_COLOUR,
                        ls=":", lw=1.2, label=f"capture radius {scenario.run.capture_radius_m:g} m"))


def trajectories_figure(scenario: Scenario, trajectory: Trajectory, seeking_time_s: float | None = None) -> Figure:
    """Fleet paths past the obstacles towards the moving source (the paper's Figs. 3, 5, 7)."""
    xlim, ylim = _plot_limits(scenario, trajectory)
    fig = Figure(figsize=_figsize(xlim, ylim, axes_width_in=7.2, extra_width_in=2.8), layout="constrained")
    ax = fig.add_subplot()
    _draw_obstacles(ax, scenario, trajectory)
    _draw_formations(ax, scenario, trajectory)
    pos = trajectory.positions_m
    for i, colour in reversed(list(enumerate(_agent_colours(pos.shape[1])))):
        ax.plot(pos[:, i, 0], pos[:, i, 1], color=colour, lw=2.4 if i == 0 else 1.0,
                label=f"agent #{i + 1}" + (" (leader)" if i == 0 else ""), zorder=3 if i == 0 else 2)
    _draw_source(ax, scenario, trajectory)
    ax.set(xlim=xlim, ylim=ylim, xlabel="x = north [m]", ylabel="y = east [m]", aspect="equal")
    ax.grid(True, lw=0.4, alpha=0.5)
    reached = f"source reached at {seeking_time_s:.2f} s" if seeking_time_s is not None else "source not reached"
    ax.set_title(f"{scenario.name}: trajectories, {_method_label(scenario)} - {reached}")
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

def animate_run(scenario: Scenario, trajectory: Trajectory, path: Path,
                max_frames: int = MAX_GIF_FRAMES, fps: int = GIF_FPS) -> Path:
    """GIF of agents (dots, short tails, graph edges), obstacles and source, looping.

    Frames are blitted: the static background (axes, ticks, source path) is rendered once and
    only the moving artists are redrawn per frame, which keeps a 150-frame GIF to a few seconds
    (``PillowWriter.grab_frame`` re-renders the whole figure twice per frame, ~10x slower).
    Pillow encodes the frames exactly as ``PillowWriter`` does.
    """
    pos, t = trajectory.positions_m, trajectory.t_s
    xlim, ylim = _plot_limits(scenario, trajectory)
    fig = Figure(figsize=_figsize(xlim, ylim, axes_width_in=5.6, extra_width_in=0.8), dpi=80, layout="constrained")
    canvas = FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    ax.set(xlim=xlim, ylim=ylim, xlabel="x = north [m]", ylabel="y = east [m]", aspect="equal")
    ax.set_title(f"{scenario.name}: {_method_label(scenario)}", fontsize=10)
    ax.grid(True, lw=0.4, alpha=0.5)
    ax.plot(*trajectory.source_centres_m.T, "--", color=_SOURCE_COLOUR, lw=0.8, alpha=0.5)
    discs = [ax.add_patch(Circle(trajectory.obstacle_centres_m[0, k], o.radius_m, color=_OBSTACLE_COLOUR,
                                 alpha=0.6, lw=0)) for k, o in enumerate(scenario.obstacles)]
    edges = ax.add_collection(LineCollection([], colors="0.5", linewidths=0.5))
    colours = _agent_colours(pos.shape[1])
    tails = [ax.plot([], [], color=c, lw=2.0 if i == 0 else 0.8)[0] for i, c in enumerate(colours)]
    dots = ax.scatter(pos[0, :, 0], pos[0, :, 1], c=colours, s=[30] + [14] * (pos.shape[1] - 1), zorder=3)
    (source,) = ax.plot([], [], "*", color=_SOURCE_COLOUR, ms=12)
    clock = ax.text(0.02, 0.96, "", transform=ax.transAxes, va="top", fontsize=9, family="monospace")
    moving = [*discs, edges, *tails, dots, source, clock]
    for artist in moving:
        artist.set_animated(True)
    canvas.draw()  # static background only: animated artists are skipped
    background = canvas.copy_from_bbox(fig.bbox)
    tail_n = max(1, int(np.searchsorted(t, t[0] + TAIL_S)))
    edge_pairs = _edges0(scenario)
    frames = []
    for i in frame_indices(len(t), max_frames):
        for k, disc in enumerate(discs):
            disc.set_center(trajectory.obstacle_centres_m[i, k])
        lo = max(0, i - tail_n)
        for a, tail in enumerate(tails):
            tail.set_data(pos[lo:i + 1, a, 0], pos[lo:i + 1, a, 1])
        dots.set_offsets(pos[i])
        edges.set_segments([[pos[i, a], pos[i, b]] for a, b in edge_pairs])
        source.set_data([trajectory.source_centres_m[i, 0]], [trajectory.source_centres_m[i, 1]])
        clock.set_text(f"t = {t[i]:5.1f} s  scale = {trajectory.scale[i]:.2f}")
        canvas.restore_region(background)
        for artist in moving:
            ax.draw_artist(artist)
        frames.append(Image.fromarray(np.asarray(canvas.buffer_rgba())[..., :3].copy()))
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
