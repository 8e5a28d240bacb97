"""The folder a run leaves behind: result.json, trajectory.csv, trajectory_wide.csv, run.mcap, the plots.

The data files first, then the plots (the slowest part): a run interrupted while drawing keeps its
data. The files are written streaming (report/run_stream.py), the plots drawn from at most
``PLOT_SAMPLES`` samples of the run, so neither a long run nor ``mass-fleet plot`` of one needs
memory in proportion to it. The plots can also be drawn later from the folder alone (:func:`plot_run_dir`, ``mass-fleet
plot``): ``trajectory.csv`` holds the motion, and ``result.json``'s provenance names the scenario
file and the ``--set`` overrides that give the obstacles and the capture radius.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

from mass_fleet.agent.tick_log import AgentTicks
from mass_fleet.config.models import Scenario
from mass_fleet.errors import MassFleetError
from mass_fleet.extras import require
from mass_fleet.report.flight_log import sim_ticks
from mass_fleet.report.results import Mode, read_trajectory_csv, result_document, write_result
from mass_fleet.report.run_stream import PLOT_SAMPLES, RunRecorder
from mass_fleet.sim.simulator import BatchResult

PLOT_NAMES = ("trajectories.png", "distances.png")
"""The plots every recorded run gets (``run.gif`` too when animated)."""


class RunDirError(MassFleetError):
    """A run folder that cannot be plotted: no result.json, no trajectory.csv, no scenario."""


def write_run_outputs(
    scenario: Scenario, mode: Mode, batch: BatchResult, out_dir: Path, animate: bool = False, extra: dict | None = None,
    plots: bool = True, ticks: dict[int, AgentTicks] | None = None, mcap: bool = True,
) -> list[Path]:
    """Write every file of one run recorded in memory (run.mcap only if ``mcap``, the plots only if
    ``plots``, ``run.gif`` only with them and ``animate``); returns their paths. ``ticks``: each
    agent's control ticks, if known. The files are written by the streaming :class:`RunRecorder`,
    so they are those of the run recorded as it went."""
    out_dir.mkdir(parents=True, exist_ok=True)
    figures = batch.figures[0]
    document = result_document(scenario, mode, figures, extra)
    if batch.trajectory is None:
        result = out_dir / "result.json"
        write_result(result, document)
        return [result]
    if plots:
        require("report", f"mass-fleet {mode} plots", ("matplotlib", "PIL"))
    with RunRecorder(scenario, out_dir, mcap=mcap, plots=plots) as recorder:
        recorder.add_trajectory(batch.trajectory)
        recorder.add_ticks(ticks or {})
        return recorder.finish(document, animate=animate, seeking_time_s=figures.seeking_time_s)


def write_sim_outputs(scenario: Scenario, batch: BatchResult, out_dir: Path, animate: bool = False,
                      extra: dict | None = None, plots: bool = True, mcap: bool = True) -> list[Path]:
    return write_run_outputs(scenario, "sim", batch, out_dir, animate=animate, extra=extra, plots=plots, mcap=mcap,
                             ticks=sim_ticks(scenario, batch))


def run_scenario_source(run_dir: Path) -> tuple[Path, list[str], str | None]:
    """The scenario file, the ``--set`` overrides and the file's SHA-256 (None: not recorded) a
    run was made from: ``result.json``'s provenance (``sim`` and ``up``), else ``run.json`` (an
    ``up`` run that wrote no result)."""
    for name in ("result.json", "run.json"):
        path = run_dir / name
        if not path.is_file():
            continue
        try:
            doc = json.loads(path.read_text(encoding="utf-8"))
            provenance = doc.get("provenance")
            if provenance:
                scenario = provenance["scenario"]
                return Path(scenario["file"]), [str(o) for o in provenance["overrides"]], scenario.get("sha256")
            if name == "run.json":
                return Path(doc["scenario"]), [str(o) for o in doc["overrides"]], None
        except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
            raise RunDirError(f"{path}: cannot read the scenario the run was made from ({exc!r})") from None
    raise RunDirError(f"{run_dir}: neither a result.json with provenance nor a run.json: not a run folder")


def plot_run_dir(run_dir: Path, scenario_file: Path | None = None, animate: bool = False,
                 warn: Callable[[str], None] = lambda text: None) -> list[Path]:
    """Draw the plots of the run in ``run_dir`` (``sim`` or ``up``) from its files; returns their paths.

    ``scenario_file`` replaces the one the run names (moved, or for a run made elsewhere); the
    run's ``--set`` overrides still apply. ``warn`` hears of a scenario file changed since the run.
    """
    from mass_fleet.config import build
    from mass_fleet.config.loader import load_scenario
    from mass_fleet.report.provenance import file_sha256

    require("report", "mass-fleet plot's PNGs", ("matplotlib", "PIL"))
    from mass_fleet.report.plots import write_run_plots

    csv_path = run_dir / "trajectory.csv"
    if not csv_path.is_file():
        raise RunDirError(f"{run_dir}: no trajectory.csv: not a recorded run (a sweep folder has none)")
    recorded, overrides, sha256 = run_scenario_source(run_dir)
    path = scenario_file or recorded
    if not path.is_file():
        raise RunDirError(f"{run_dir} was run from {path}, which is not there: pass --scenario FILE")
    if scenario_file is None and sha256 and file_sha256(path) != sha256:
        warn(f"{path} changed since the run: the plots show its obstacles as they are now")
    scenario = load_scenario(path, overrides)
    obstacles = build.obstacles(scenario)
    try:
        trajectory = read_trajectory_csv(csv_path, obstacles.centres, max_samples=PLOT_SAMPLES)
    except (OSError, ValueError, IndexError) as exc:
        raise RunDirError(f"{csv_path}: not a trajectory.csv: {exc}") from None
    if trajectory.positions_m.shape[1] != scenario.fleet.agent_count:
        raise RunDirError(f"{csv_path} has {trajectory.positions_m.shape[1]} agents, {path} "
                          f"{scenario.fleet.agent_count}: not the run's scenario")
    return write_run_plots(scenario, trajectory, run_dir, animate=animate, seeking_time_s=_seeking_time(run_dir))


def _seeking_time(run_dir: Path) -> float | None:
    """result.json's seeking time; None (the plots compute it) when not reached or not written."""
    try:
        value = json.loads((run_dir / "result.json").read_text(encoding="utf-8")).get("seeking_time_s")
    except (OSError, ValueError, AttributeError):
        return None
    return float(value) if isinstance(value, (int, float)) else None
