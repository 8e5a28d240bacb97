"""``result.json`` (schema ``mass-fleet/result/1`` of SCENARIOS.md) and ``trajectory.csv``.

The simulator and the fleet write both files with these functions, so a tool reading one reads
the other. Floats are rounded to the micrometre/microsecond: more digits are noise, and equal
inputs must give byte-equal files (lockstep runs are compared that way).
"""

from __future__ import annotations

import itertools
import json
from pathlib import Path
from typing import IO, Any, Literal

import numpy as np

from mass_fleet.config.models import Scenario
from mass_fleet.core.metrics import RunFigures
from mass_fleet.sim.simulator import Trajectory

SCHEMA = "mass-fleet/result/1"
Mode = Literal["sim", "lockstep", "realtime"]
_DIGITS = 6


def _r(x: float | None) -> float | None:
    return None if x is None else round(float(x), _DIGITS)


def result_document(scenario: Scenario, mode: Mode, figures: RunFigures, extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """The result as a JSON-ready dict, keys in the schema's order, project keys after."""
    doc: dict[str, Any] = {
        "schema": SCHEMA,
        "scenario": scenario.name,
        "mode": mode,
        "reached": figures.reached,
        "seeking_time_s": _r(figures.seeking_time_s),
        "duration_s": _r(figures.duration_s),
        "obstacles": [
            {
                "name": o.name,
                "leader_min_edge_distance_m": _r(o.leader_min_edge_distance_m),
                "fleet_min_edge_distance_m": _r(o.fleet_min_edge_distance_m),
                "closest_agent": o.closest_agent,
            }
            for o in figures.obstacles
        ],
        "collisions": [{"agent": c["agent"], "obstacle": c["obstacle"], "t_s": _r(c["t_s"])} for c in figures.collisions],  # type: ignore[arg-type]
        "min_inter_agent_distance_m": _r(figures.min_inter_agent_distance_m),
        "formation_rms_error_m": {"final": _r(figures.formation_rms_final_m), "max": _r(figures.formation_rms_max_m)},
        "min_scale": _r(figures.min_scale),
        "first_shrink_t_s": _r(figures.first_shrink_t_s),
        "max_speed_m_s": _r(figures.max_speed_m_s),
        "agents": figures.agents,
    }
    doc.update(figures.extra)
    doc.update(extra or {})
    return doc


def write_result(path: Path, document: dict[str, Any]) -> None:
    path.write_text(json.dumps(document, indent=2) + "\n", encoding="utf-8")


TRAJECTORY_COLUMNS = ("t_s", "agent", "x_m", "y_m", "vx_m_s", "vy_m_s", "scale", "source_x_m", "source_y_m")


_CSV_ROW = "%.6f,%d,%.6f,%.6f,%.6f,%.6f,%.6f,%.6f,%.6f\r\n"
"""One row as Python's csv module writes it (its default line end is CRLF), micrometre floats."""
_CSV_ROWS_PER_BLOCK = 20_000


TRAJECTORY_HEADER = ",".join(TRAJECTORY_COLUMNS) + "\r\n"


def write_trajectory_rows(fh: IO[str], trajectory: Trajectory) -> None:
    """Append ``trajectory``'s samples to an open ``trajectory.csv`` (after its header): one row per
    agent per sample; ``agent`` is 1-based, x = north, y = east.

    Formatted a block of rows per ``%`` operation: a ``csv.writer`` row at a time took most of a
    short run's wall time. The bytes are csv's (tests/report/test_results.py holds them equal), and
    a trajectory written in blocks gives the same bytes as written at once.
    """
    t_count, n = trajectory.positions_m.shape[:2]
    for first in range(0, t_count, max(1, _CSV_ROWS_PER_BLOCK // max(n, 1))):
        part = slice(first, first + max(1, _CSV_ROWS_PER_BLOCK // max(n, 1)))
        positions = trajectory.positions_m[part]
        table = np.empty((positions.shape[0], n, len(TRAJECTORY_COLUMNS)))
        table[:, :, 0] = trajectory.t_s[part, None]
        table[:, :, 1] = np.arange(1, n + 1)[None, :]
        table[:, :, 2:4] = positions
        table[:, :, 4:6] = trajectory.velocities_m_s[part]
        table[:, :, 6] = trajectory.scale[part, None]
        table[:, :, 7:9] = trajectory.source_centres_m[part, None, :]
        rows = table.reshape(-1, len(TRAJECTORY_COLUMNS))
        fh.write((_CSV_ROW * len(rows)) % tuple(rows.ravel().tolist()))


def write_trajectory_csv(path: Path, trajectory: Trajectory) -> None:
    """``trajectory.csv`` of a whole trajectory (see :func:`write_trajectory_rows`)."""
    with path.open("w", newline="", encoding="utf-8") as fh:
        fh.write(TRAJECTORY_HEADER)
        write_trajectory_rows(fh, trajectory)


def read_trajectory_csv(path: Path, obstacle_centres: Any = None, max_samples: int | None = None) -> Trajectory:
    """Read a ``trajectory.csv`` back (obstacle centres are not in it: pass a function of t or None).

    ``max_samples``: read the file a block at a time and keep at most about that many samples,
    evenly thinned, and the last one (memory bounded whatever the file's length).
    """
    from mass_fleet.report.thinning import EvenThinning

    if max_samples is None:
        data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
        return _trajectory_of(data, int(data[:, 1].max()), obstacle_centres)
    thinning, n, carry = EvenThinning(max_samples), 0, np.zeros((0, len(TRAJECTORY_COLUMNS)))
    with path.open(encoding="utf-8") as fh:
        if next(fh, None) is None:
            raise ValueError("empty file")
        while lines := list(itertools.islice(fh, _READ_LINES)):
            data = np.concatenate([carry, np.loadtxt(lines, delimiter=",", ndmin=2)])
            n = n or int(data[:, 1].max())  # the first block holds the first sample's rows
            if n < 1:
                raise ValueError("no agent column")
            whole = len(data) // n * n
            if whole:
                thinning.feed(_trajectory_of(data[:whole], n, None))
            carry = data[whole:]
    kept = thinning.result()
    if kept is None:
        raise ValueError("no samples")
    if obstacle_centres is not None:
        kept.obstacle_centres_m = np.array([obstacle_centres(t) for t in kept.t_s]).reshape(len(kept.t_s), -1, 2)
    return kept


_READ_LINES = 65_536


def _trajectory_of(data: np.ndarray, n: int, obstacle_centres: Any) -> Trajectory:
    rows = data.reshape(-1, n, data.shape[1])
    t_s = rows[:, 0, 0]
    oc = np.zeros((len(t_s), 0, 2)) if obstacle_centres is None else np.array([obstacle_centres(t) for t in t_s])
    return Trajectory(t_s, rows[:, :, 2:4], rows[:, :, 4:6], rows[:, 0, 6], rows[:, 0, 7:9], oc)
