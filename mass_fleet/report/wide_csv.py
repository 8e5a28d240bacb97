"""``trajectory_wide.csv``: the trajectory one row per time, a column per agent and field.

The samples of ``trajectory.csv`` (long format, one row per agent per step), laid out as PlotJuggler's
CSV loader and ``pandas.read_csv`` take a time series: time column ``t_s``, then ``agent<i>/n_m``,
``agent<i>/e_m``, ``agent<i>/vn_m_s``, ``agent<i>/ve_m_s``, ``agent<i>/formation_error_m`` per agent,
``source/n_m``, ``source/e_m``, ``formation/scale``, ``formation/rms_error_m`` and ``<obstacle>/n_m``,
``<obstacle>/e_m`` per obstacle. A ``/`` makes PlotJuggler file the series in a tree (``agent1`` >
``n_m``). North/east as in truth.csv: the long CSV's ``x_m, y_m, vx_m_s, vy_m_s, source_x_m,
source_y_m`` are ``n_m, e_m, vn_m_s, ve_m_s, source/n_m, source/e_m`` here.
"""

from __future__ import annotations

from typing import IO

import numpy as np

from mass_fleet.report.flight_log import FlightLog

AGENT_FIELDS = ("n_m", "e_m", "vn_m_s", "ve_m_s", "formation_error_m")


def wide_columns(agents: int, obstacle_names: tuple[str, ...] | list[str]) -> list[str]:
    return ["t_s", *(f"agent{i}/{f}" for i in range(1, agents + 1) for f in AGENT_FIELDS),
            "source/n_m", "source/e_m", "formation/scale", "formation/rms_error_m",
            *(f"{name}/{axis}" for name in obstacle_names for axis in ("n_m", "e_m"))]


def write_wide_rows(fh: IO[str], record: FlightLog) -> None:
    """Append one row per sample of ``record``'s trajectory (a block of the run, in time order) to an
    open ``trajectory_wide.csv``, micrometre/microsecond digits as the long CSV. Rows are formatted
    one by one, so a run written in blocks gives the bytes of one written at once."""
    traj = record.trajectory
    t_count, n = traj.positions_m.shape[:2]
    per_agent = np.concatenate([traj.positions_m, traj.velocities_m_s,
                                np.linalg.norm(record.formation_errors_m, axis=-1)[:, :, None]], axis=-1)
    table = np.column_stack([
        traj.t_s, per_agent.reshape(t_count, n * len(AGENT_FIELDS)), traj.source_centres_m, traj.scale,
        record.formation_rms_m, traj.obstacle_centres_m.reshape(t_count, -1),
    ])
    np.savetxt(fh, table, fmt="%.6f", delimiter=",")


def wide_header(agents: int, obstacle_names: tuple[str, ...] | list[str]) -> str:
    return ",".join(wide_columns(agents, obstacle_names)) + "\n"
