"""``result.json`` (schema ``mass-fleet/result/1`` of SCENARIOS.md) and ``trajectory.csv``.

The simulator and the fleet write both files with these functions, so a tool reading one reads
the other. Floats are rounded to the micrometre/microsecond: more digits are noise, and equal
inputs must give byte-equal files (lockstep runs are compared that way).
"""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any, Literal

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


def write_trajectory_csv(path: Path, trajectory: Trajectory) -> None:
    """Long format, one row per agent per physics step; ``agent`` is 1-based, x = north, y = east."""
    t_count, n = trajectory.positions_m.shape[:2]
    with path.open("w", newline="", encoding="utf-8") as fh:
        out = csv.writer(fh)
        out.writerow(TRAJECTORY_COLUMNS)
        for k in range(t_count):
            t = f"{trajectory.t_s[k]:.6f}"
            s = f"{trajectory.scale[k]:.6f}"
            sx, sy = (f"{v:.6f}" for v in trajectory.source_centres_m[k])
            for i in range(n):
                x, y = trajectory.positions_m[k, i]
                vx, vy = trajectory.velocities_m_s[k, i]
                out.writerow((t, i + 1, f"{x:.6f}", f"{y:.6f}", f"{vx:.6f}", f"{vy:.6f}", s, sx, sy))


def read_trajectory_csv(path: Path, obstacle_centres: Any = None) -> Trajectory:
    """Read a ``trajectory.csv`` back (obstacle centres are not in it: pass a function of t or None)."""
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    n = int(data[:, 1].max())
    rows = data.reshape(-1, n, data.shape[1])
    t_s = rows[:, 0, 0]
    oc = np.zeros((len(t_s), 0, 2)) if obstacle_centres is None else np.array([obstacle_centres(t) for t in t_s])
    return Trajectory(t_s, rows[:, :, 2:4], rows[:, :, 4:6], rows[:, 0, 6], rows[:, 0, 7:9], oc)
