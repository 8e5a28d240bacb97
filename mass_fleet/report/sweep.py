"""Monte-Carlo sweep statistics: how often and how safely the fleet arrives over many seeds."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from rich.console import Console
from rich.table import Table

from mass_fleet.config.models import Scenario
from mass_fleet.sim.simulator import BatchResult

SWEEP_SCHEMA = "mass-fleet/sweep/1"


def _quantiles(values: Sequence[float]) -> dict[str, float | None]:
    if len(values) == 0:
        return {"min": None, "p10": None, "median": None, "p90": None, "max": None}
    a = np.asarray(values, dtype=float)
    q = np.quantile(a, [0.1, 0.5, 0.9])
    return {"min": round(float(a.min()), 6), "p10": round(float(q[0]), 6), "median": round(float(q[1]), 6),
            "p90": round(float(q[2]), 6), "max": round(float(a.max()), 6)}


def sweep_document(scenario: Scenario, batch: BatchResult, overrides: Sequence[str] = ()) -> dict[str, Any]:
    """Success rate, seeking-time distribution, collisions and minimum distances over the runs."""
    figs = batch.figures
    reached = [f for f in figs if f.reached]
    times = [f.seeking_time_s for f in reached if f.seeking_time_s is not None]
    obstacles = []
    for k, name in enumerate(f.name for f in (figs[0].obstacles if figs else [])):
        obstacles.append({
            "name": name,
            "leader_min_edge_distance_m": _quantiles([f.obstacles[k].leader_min_edge_distance_m for f in figs]),
            "fleet_min_edge_distance_m": _quantiles([f.obstacles[k].fleet_min_edge_distance_m for f in figs]),
        })
    return {
        "schema": SWEEP_SCHEMA,
        "scenario": scenario.name,
        "overrides": list(overrides),
        "runs": len(figs),
        "seeds": [batch.seeds[0], batch.seeds[-1]] if batch.seeds else [],
        "success_rate": round(len(reached) / len(figs), 6) if figs else 0.0,
        "runs_with_collision": sum(1 for f in figs if f.collisions),
        "collisions": sum(len(f.collisions) for f in figs),
        "seeking_time_s": _quantiles(times),
        "obstacles": obstacles,
        "min_inter_agent_distance_m": _quantiles([f.min_inter_agent_distance_m for f in figs]),
        "per_run": [
            {"seed": s, "reached": f.reached, "seeking_time_s": None if f.seeking_time_s is None else round(f.seeking_time_s, 6),
             "collisions": len(f.collisions), "min_inter_agent_distance_m": round(f.min_inter_agent_distance_m, 6)}
            for s, f in zip(batch.seeds, figs, strict=True)
        ],
    }


def write_sweep(out_dir: Path, document: dict[str, Any]) -> Path:
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / "sweep.json"
    path.write_text(json.dumps(document, indent=1) + "\n", encoding="utf-8")
    return path


def print_sweep(doc: dict[str, Any], path: Path) -> None:
    console = Console() if Console().is_terminal else Console(width=160)
    st = doc["seeking_time_s"]
    console.print(
        f"[bold]{doc['scenario']}[/bold]: {doc['runs']} runs, success rate {100 * doc['success_rate']:.1f} %, "
        f"collisions {doc['collisions']} (in {doc['runs_with_collision']} runs)"
    )
    if st["median"] is not None:
        console.print(f"seeking time: median {st['median']:.2f} s, p90 {st['p90']:.2f} s (min {st['min']:.2f}, max {st['max']:.2f})")
    table = Table(title="minimum edge distance over the runs [m]: min / p10 / median")
    for col in ("obstacle", "agent 1", "whole fleet"):
        table.add_column(col, justify="right")
    for o in doc["obstacles"]:
        lead, fleet = o["leader_min_edge_distance_m"], o["fleet_min_edge_distance_m"]
        table.add_row(o["name"], f"{lead['min']:.2f} / {lead['p10']:.2f} / {lead['median']:.2f}",
                      f"{fleet['min']:.2f} / {fleet['p10']:.2f} / {fleet['median']:.2f}")
    console.print(table)
    pair = doc["min_inter_agent_distance_m"]
    console.print(f"closest two agents: min {pair['min']:.2f} m, median {pair['median']:.2f} m")
    console.print(f"wrote {path}")
