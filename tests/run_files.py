"""A run's files read back, each with its own library, and checked against result.json and trajectory.csv.

run.mcap with mcap's reader, trajectory_wide.csv and trajectory.csv with the csv module. Shared by the
simulator's tests (tests/report) and the fleet's (tests/system), which run the same checks on their
own runs.
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

FOXGLOVE_TOPICS = {"/scene": "foxglove.SceneUpdate", "/paths": "foxglove.SceneUpdate", "/tf": "foxglove.FrameTransforms",
                   "/log": "foxglove.Log"}


@dataclass
class McapRun:
    schemas: dict[str, str] = field(default_factory=dict)
    """Topic -> schema name."""
    encodings: set[tuple[str, str]] = field(default_factory=set)
    """(schema encoding, message encoding) pairs."""
    messages: dict[str, list[tuple[int, dict[str, Any]]]] = field(default_factory=dict)
    """Topic -> (log time ns, decoded message), in log-time order."""
    problems: list[str] = field(default_factory=list)
    """Messages that break their channel's schema."""
    attachments: dict[str, bytes] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)


def read_mcap(path: Path) -> McapRun:
    """Every message of ``path``, each checked against its channel's JSON Schema by a validator
    compiled once per schema (fastjsonschema: a canonical run's 57 000 messages read and checked
    in 2.1 s, where walking each through the schema took 5.2 s)."""
    import fastjsonschema
    import orjson
    from mcap.reader import make_reader

    run = McapRun()
    validators: dict[int, Callable[[Any], Any]] = {}
    with path.open("rb") as fh:
        reader = make_reader(fh)
        for schema, channel, message in reader.iter_messages(log_time_order=False):  # file order: sorted below
            run.schemas[channel.topic] = schema.name
            run.encodings.add((schema.encoding, channel.message_encoding))
            decoded = orjson.loads(message.data)
            if schema.id not in validators:
                validators[schema.id] = fastjsonschema.compile(json.loads(schema.data))
            if len(run.problems) < 20:
                try:
                    validators[schema.id](decoded)
                except fastjsonschema.JsonSchemaValueException as exc:
                    run.problems.append(f"{channel.topic}: {exc.message}")
            run.messages.setdefault(channel.topic, []).append((message.log_time, decoded))
        run.attachments = {a.name: a.data for a in reader.iter_attachments()}
        run.metadata = {m.name: m.metadata for m in reader.iter_metadata()}
    for messages in run.messages.values():
        # log-time order, ties in file order: what mcap's own log_time_order gives, without its heap
        messages.sort(key=lambda m: m[0])
    return run


def long_rows(out: Path) -> list[dict[str, str]]:
    with (out / "trajectory.csv").open(newline="") as fh:
        return list(csv.DictReader(fh))


def assert_mcap_matches_the_run(out: Path, capture_radius_m: float, agents_with_ticks: set[int] | None = None) -> McapRun:
    """run.mcap against result.json and trajectory.csv; ``agents_with_ticks``: those expected to have a
    control channel (default all)."""
    result = json.loads((out / "result.json").read_text())
    n = result["agents"]
    run = read_mcap(out / "run.mcap")
    ticking = set(range(1, n + 1)) if agents_with_ticks is None else agents_with_ticks
    expected = {**FOXGLOVE_TOPICS, "/source": "mass_fleet.Source", "/formation": "mass_fleet.Formation",
                "/obstacles": "mass_fleet.Obstacles",
                **{f"/agent{i}/state": "mass_fleet.AgentState" for i in range(1, n + 1)},
                **{f"/agent{i}/control": f"mass_fleet.AgentTick.agent{i}" for i in ticking}}
    assert run.schemas == expected
    assert run.encodings == {("jsonschema", "json")}
    assert run.problems == []
    # the end of the run is the result's, and there every agent is where trajectory.csv's last rows say
    rows = long_rows(out)
    end_ns = round(result["duration_s"] * 1e9)
    for row in rows[-n:]:
        t_ns, state = run.messages[f"/agent{row['agent']}/state"][-1]
        assert t_ns == end_ns == round(float(row["t_s"]) * 1e9)
        assert (state["n_m"], state["e_m"], state["vn_m_s"], state["ve_m_s"]) == \
            tuple(float(row[k]) for k in ("x_m", "y_m", "vx_m_s", "vy_m_s"))
    # agent 1 reached the source when the result says, by its own distance channel
    logged = [t for t, m in run.messages["/log"] if m["message"] == "agent 1 reached the source"]
    inside = [t for t, m in run.messages["/source"] if m["leader_distance_m"] <= capture_radius_m]
    if result["reached"]:
        assert logged == [round(result["seeking_time_s"] * 1e9)]
        assert inside and inside[0] >= logged[0] and inside[-1] == end_ns
    else:
        assert logged == [] and inside == []
    # the formation error ends where the result's does, and never passes its maximum
    rms = [m["rms_error_m"] for _, m in run.messages["/formation"]]
    assert math.isclose(rms[-1], result["formation_rms_error_m"]["final"], abs_tol=2e-6)
    assert max(rms) <= result["formation_rms_error_m"]["max"] + 2e-6
    # no agent came nearer an obstacle than the result's minimum
    for o in result["obstacles"]:
        assert min(m[o["name"]]["fleet_edge_m"] for _, m in run.messages["/obstacles"]) >= o["fleet_min_edge_distance_m"] - 2e-6
    assert json.loads(run.attachments["result.json"]) == result
    assert run.metadata["mass_fleet.result"]["scenario"] == result["scenario"]
    return run


def assert_wide_csv_matches_the_run(out: Path) -> list[dict[str, str]]:
    """trajectory_wide.csv: one row per time of trajectory.csv, every value the long row's, ending on the result."""
    result = json.loads((out / "result.json").read_text())
    n = result["agents"]
    with (out / "trajectory_wide.csv").open(newline="") as fh:
        wide = list(csv.DictReader(fh))
    long = long_rows(out)
    assert len(long) == n * len(wide)
    names = {f"agent{i}/{f}" for i in range(1, n + 1) for f in ("n_m", "e_m", "vn_m_s", "ve_m_s", "formation_error_m")}
    assert names <= set(wide[0]) and {"t_s", "source/n_m", "source/e_m", "formation/scale", "formation/rms_error_m"} <= set(wide[0])
    for k, row in enumerate(wide):
        for i in range(n):
            lr = long[k * n + i]
            assert lr["t_s"] == row["t_s"] and lr["agent"] == str(i + 1)
            a = f"agent{i + 1}/"
            assert (row[a + "n_m"], row[a + "e_m"], row[a + "vn_m_s"], row[a + "ve_m_s"]) == \
                (lr["x_m"], lr["y_m"], lr["vx_m_s"], lr["vy_m_s"])
        assert (row["source/n_m"], row["source/e_m"], row["formation/scale"]) == \
            (long[k * n]["source_x_m"], long[k * n]["source_y_m"], long[k * n]["scale"])
    assert float(wide[-1]["t_s"]) == result["duration_s"]
    assert math.isclose(float(wide[-1]["formation/rms_error_m"]), result["formation_rms_error_m"]["final"], abs_tol=2e-6)
    assert math.isclose(max(float(r["formation/rms_error_m"]) for r in wide), result["formation_rms_error_m"]["max"], abs_tol=2e-6)
    return wide
