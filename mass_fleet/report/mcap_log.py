"""``run.mcap``: one run for Foxglove (open it as a local file), written with the ``mcap`` library.

Every channel is JSON (``jsonschema`` schemas). Time: a message's log and publish time is the
flight time since release in nanoseconds, so t = 0 is the release and Foxglove's clock reads
1970-01-01 00:00:00 there. Topics:

=======================  ==================================  ================================================
topic                    schema                              what (STATE_RATE_HZ unless said)
=======================  ==================================  ================================================
``/scene``               ``foxglove.SceneUpdate``            agents (spheres, labels), their formation slots
                                                             (cubes), the source (capture sphere), obstacles
``/paths``               ``foxglove.SceneUpdate``            every agent's whole path, once at t = 0
``/tf``                  ``foxglove.FrameTransforms``        ``enu`` -> ``agent<i>``
``/log``                 ``foxglove.Log``                    release, contacts, capture, silent agents, end
``/agent<i>/state``      ``mass_fleet.AgentState``           position, velocity, formation error
``/agent<i>/control``    ``mass_fleet.AgentTick.agent<i>``   every control tick: the telemetry the law used,
                                                             u, the velocity setpoint, scale, neighbours
                                                             used and their samples' ages, phase
``/source``              ``mass_fleet.Source``               centre, agent 1's distance to it
``/formation``           ``mass_fleet.Formation``            scale, RMS error
``/obstacles``           ``mass_fleet.Obstacles``            per obstacle: centre, agent 1's and the fleet's
                                                             edge distance, the closest agent
=======================  ==================================  ================================================

The 3D scene is in frame ``enu`` (x east, y north, z up, so Foxglove's top view has north up); the
JSON channels use the project's north/east. The result document is attached (``result.json``) and
its scalars are the metadata record ``mass_fleet.result`` (strings as they are, the others as
JSON). The library is optional (the ``report`` extra): without it the run is written without this
file, with one log line.

The file is written streaming (:class:`McapSpool`): the trajectory's and the ticks' messages go to
two temporary spool files, each in time order, as the run is recorded; at its end, when the whole
paths (``/paths``, at t = 0) and the events are known, the spools are merged into ``run.mcap``
in log-time order, so memory does not grow with the run. ``/paths`` holds at most
``PATH_POINTS`` points per agent (every 0.1 s, thinned evenly on longer runs).
"""

from __future__ import annotations

import heapq
import json
import logging
import math
import struct
import tempfile
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import IO, Any

import numpy as np

from mass_fleet.agent.tick_log import AgentTicks
from mass_fleet.report import foxglove_schemas as fox
from mass_fleet.report.flight_log import FlightLog, RunEvent, sample_indices

log = logging.getLogger("mass_fleet.report")
STATE_RATE_HZ = 20.0
"""The trajectory's channels (scene, frames, states, source, formation, obstacles): a smooth replay
at a fraction of the control rate's messages; the physics-rate trajectory is in the CSVs."""
PATH_EVERY_S = 0.1
"""``/paths``: one point per agent every this often."""
PATH_POINTS = 5000
"""At most this many points per agent in ``/paths`` (a longer run's points are thinned evenly)."""
AGENT_DIAMETER_M = 1.0
FRAME = "enu"
_LEADER, _FOLLOWER = fox.color(0.9, 0.2, 0.2), fox.color(0.2, 0.45, 0.9)
_SLOT, _SOURCE, _OBSTACLE = fox.color(0.2, 0.45, 0.9, 0.35), fox.color(1.0, 0.8, 0.1, 0.4), fox.color(0.5, 0.5, 0.5, 0.7)
_WHITE = fox.color(1.0, 1.0, 1.0)


def _dumps(message: Any) -> bytes:
    """Compact JSON by orjson (the report extra's): ten times the standard library's encoder, which
    was two thirds of the time to write static.yaml's 57 000 messages."""
    import orjson

    return orjson.dumps(message)  # type: ignore[no-any-return]


def _ns(t_s: float) -> int:
    return int(round(float(t_s) * 1e9))


def _r(x: float) -> float:
    return round(float(x), 6)


def _own_schemas(agents: int, neighbours: dict[int, list[int]], obstacle_names: list[str]) -> dict[str, Any]:
    """The ``mass_fleet.*`` channels' schemas: one tick schema per agent, which names that agent's neighbours."""
    num, text, integer = {"type": "number"}, {"type": "string"}, {"type": "integer"}
    nullable = {"type": ["number", "null"]}

    def obj(**props: Any) -> dict[str, Any]:
        return {"type": "object", "properties": props, "required": list(props)}

    state = obj(t_s=num, n_m=num, e_m=num, vn_m_s=num, ve_m_s=num, speed_m_s=num, formation_error_n_m=num,
                formation_error_e_m=num, formation_error_m=num)
    schemas = {"mass_fleet.AgentState": state,
               "mass_fleet.Source": obj(t_s=num, n_m=num, e_m=num, leader_distance_m=num),
               "mass_fleet.Formation": obj(t_s=num, scale=num, rms_error_m=num),
               "mass_fleet.Obstacles": obj(t_s=num, **{name: obj(n_m=num, e_m=num, radius_m=num, leader_edge_m=num,
                                                                   fleet_edge_m=num, closest_agent=integer)
                                                         for name in obstacle_names})}
    for i in range(1, agents + 1):
        schemas[f"mass_fleet.AgentTick.agent{i}"] = obj(
            t_s=num, tick=integer, phase=text, n_m=num, e_m=num, vn_m_s=num, ve_m_s=num, accel_n_m_s2=num,
            accel_e_m_s2=num, setpoint_vn_m_s=num, setpoint_ve_m_s=num, scale=num, neighbours_used=integer,
            neighbour_ages_s=obj(**{f"agent{j}": nullable for j in neighbours.get(i, [])}))
    return schemas


def _scene(record: FlightLog, k: int, altitude_m: float, radii: np.ndarray) -> dict[str, Any]:
    traj, scenario = record.trajectory, record.scenario
    t_ns = _ns(traj.t_s[k])
    offsets = np.asarray(scenario.fleet.formation_m, dtype=float)
    leader = traj.positions_m[k, 0]
    entities = []
    for i, (n, e) in enumerate(traj.positions_m[k]):
        rgba = _LEADER if i == 0 else _FOLLOWER
        size = {"x": AGENT_DIAMETER_M, "y": AGENT_DIAMETER_M, "z": AGENT_DIAMETER_M}
        entities.append(fox.entity(t_ns, FRAME, f"agent{i + 1}",
                                   spheres=[{"pose": fox.pose_at(_r(e), _r(n), altitude_m), "size": size, "color": rgba}],
                                   texts=[fox.label(_r(e), _r(n), altitude_m + 1.0, str(i + 1), _WHITE)]))
    slots = leader + traj.scale[k] * (offsets[1:] - offsets[0])
    cube = {"x": 0.4, "y": 0.4, "z": 0.4}
    entities.append(fox.entity(t_ns, FRAME, "formation", cubes=[
        {"pose": fox.pose_at(_r(e), _r(n), altitude_m), "size": cube, "color": _SLOT} for n, e in slots]))
    sn, se = traj.source_centres_m[k]
    d = 2.0 * scenario.run.capture_radius_m
    entities.append(fox.entity(t_ns, FRAME, "source",
                               spheres=[{"pose": fox.pose_at(_r(se), _r(sn), altitude_m), "size": {"x": d, "y": d, "z": d},
                                         "color": _SOURCE}],
                               texts=[fox.label(_r(se), _r(sn), altitude_m + d, "source", _SOURCE)]))
    height = 2.0 * altitude_m
    for o, (n, e), r in zip(scenario.obstacles, traj.obstacle_centres_m[k], radii, strict=True):
        entities.append(fox.entity(t_ns, FRAME, f"obstacle/{o.name}",
                                   cylinders=[{"pose": fox.pose_at(_r(e), _r(n), altitude_m),
                                               "size": {"x": 2 * float(r), "y": 2 * float(r), "z": height},
                                               "bottom_scale": 1.0, "top_scale": 1.0, "color": _OBSTACLE}],
                                   texts=[fox.label(_r(e), _r(n), height, o.name, _WHITE)]))
    return {"deletions": [], "entities": entities}


def _paths(positions_m: np.ndarray, altitude_m: float) -> dict[str, Any]:
    """``/paths`` through ``positions_m`` (K, N, 2)."""
    lines = []
    for i in range(positions_m.shape[1]):
        points = [{"x": _r(e), "y": _r(n), "z": altitude_m} for n, e in positions_m[:, i]]
        lines.append({"type": fox.LINE_STRIP, "pose": fox.pose_at(0.0, 0.0, 0.0), "thickness": 0.1, "scale_invariant": False,
                      "points": points, "color": _LEADER if i == 0 else _FOLLOWER, "colors": [], "indices": []})
    return {"deletions": [], "entities": [fox.entity(0, FRAME, "paths", lines=lines)]}


def _rounded(a: np.ndarray) -> list[Any]:
    """As Python floats at the CSVs' micrometre digits (vectorised: rounding value by value cost most of the write)."""
    return np.round(np.asarray(a, dtype=float), 6).tolist()  # type: ignore[no-any-return]


def _state_messages(record: FlightLog, idx: np.ndarray | None = None) -> list[tuple[int, str, bytes]]:
    """The trajectory's channels at the samples ``idx`` of ``record.trajectory`` (default: at
    STATE_RATE_HZ and its last sample)."""
    traj, scenario = record.trajectory, record.scenario
    altitude = float(scenario.fleet.altitude_m)
    radii = np.array([o.radius_m for o in scenario.obstacles], dtype=float)
    names = [o.name for o in scenario.obstacles]
    if idx is None:
        idx = sample_indices(traj.t_s, 1.0 / STATE_RATE_HZ)
    n = traj.positions_m.shape[1]
    pos, vel, err = traj.positions_m[idx], traj.velocities_m_s[idx], record.formation_errors_m[idx]
    obstacles = traj.obstacle_centres_m[idx]
    source = traj.source_centres_m[idx]
    edges = np.linalg.norm(pos[:, :, None, :] - obstacles[:, None, :, :], axis=-1) - radii[None, None, :]  # (K, N, M)
    t_s, ns = _rounded(traj.t_s[idx]), [_ns(t) for t in traj.t_s[idx]]
    p, v, e = _rounded(pos), _rounded(vel), _rounded(err)
    speed, err_norm = _rounded(np.linalg.norm(vel, axis=-1)), _rounded(np.linalg.norm(err, axis=-1))
    src, lead = _rounded(source), _rounded(np.linalg.norm(pos[:, 0] - source, axis=-1))
    scale, rms = _rounded(traj.scale[idx]), _rounded(record.formation_rms_m[idx])
    centres, lead_edge, fleet_edge = _rounded(obstacles), _rounded(edges[:, 0]), _rounded(edges.min(axis=1))
    closest = (edges.argmin(axis=1) + 1).tolist()
    out = []
    for k, t_ns in enumerate(ns):
        t = t_s[k]
        out.append((t_ns, "/scene", _dumps(_scene(record, int(idx[k]), altitude, radii))))
        out.append((t_ns, "/tf", _dumps({"transforms": [
            {"timestamp": fox.time_of(t_ns), "parent_frame_id": FRAME, "child_frame_id": f"agent{i + 1}",
             "translation": {"x": p[k][i][1], "y": p[k][i][0], "z": altitude}, "rotation": fox.IDENTITY}
            for i in range(n)]})))
        for i in range(n):
            out.append((t_ns, f"/agent{i + 1}/state", _dumps({
                "t_s": t, "n_m": p[k][i][0], "e_m": p[k][i][1], "vn_m_s": v[k][i][0], "ve_m_s": v[k][i][1],
                "speed_m_s": speed[k][i], "formation_error_n_m": e[k][i][0], "formation_error_e_m": e[k][i][1],
                "formation_error_m": err_norm[k][i]})))
        out.append((t_ns, "/source", _dumps({"t_s": t, "n_m": src[k][0], "e_m": src[k][1], "leader_distance_m": lead[k]})))
        out.append((t_ns, "/formation", _dumps({"t_s": t, "scale": scale[k], "rms_error_m": rms[k]})))
        out.append((t_ns, "/obstacles", _dumps({"t_s": t, **{name: {
            "n_m": centres[k][m][0], "e_m": centres[k][m][1], "radius_m": float(radii[m]), "leader_edge_m": lead_edge[k][m],
            "fleet_edge_m": fleet_edge[k][m], "closest_agent": closest[k][m]} for m, name in enumerate(names)}})))
    return out


def _tick_messages(agent: int, ticks: AgentTicks) -> list[tuple[int, str, bytes]]:
    topic = f"/agent{agent}/control"
    t_s, pos, vel = _rounded(ticks.t_s), _rounded(ticks.pos_m), _rounded(ticks.vel_m_s)
    u, sp, scale = _rounded(ticks.accel_m_s2), _rounded(ticks.velocity_setpoints_m_s), _rounded(ticks.scale)
    ages = {f"agent{j}": [None if math.isnan(x) else x for x in _rounded(a)] for j, a in sorted(ticks.neighbour_ages_s.items())}
    tick, used = ticks.tick.tolist(), ticks.neighbours_used.tolist()
    return [(_ns(t), topic, _dumps({
        "t_s": t, "tick": tick[k], "phase": ticks.phase[k], "n_m": pos[k][0], "e_m": pos[k][1],
        "vn_m_s": vel[k][0], "ve_m_s": vel[k][1], "accel_n_m_s2": u[k][0], "accel_e_m_s2": u[k][1],
        "setpoint_vn_m_s": sp[k][0], "setpoint_ve_m_s": sp[k][1], "scale": scale[k], "neighbours_used": used[k],
        "neighbour_ages_s": {name: a[k] for name, a in ages.items()}})) for k, t in enumerate(t_s)]


def _topics(agents: int, tick_agents: Iterable[int]) -> dict[str, str]:
    """Topic -> schema name."""
    topics = {"/scene": "foxglove.SceneUpdate", "/paths": "foxglove.SceneUpdate", "/tf": "foxglove.FrameTransforms",
              "/log": "foxglove.Log", "/source": "mass_fleet.Source", "/formation": "mass_fleet.Formation",
              "/obstacles": "mass_fleet.Obstacles"}
    with_ticks = set(tick_agents)
    for i in range(1, agents + 1):
        topics[f"/agent{i}/state"] = "mass_fleet.AgentState"
        if i in with_ticks:
            topics[f"/agent{i}/control"] = f"mass_fleet.AgentTick.agent{i}"
    return topics


def mcap_available() -> bool:
    """Whether run.mcap can be written; if not, says so in one log line."""
    try:
        import mcap.writer  # noqa: F401
        import orjson  # noqa: F401 - used by _dumps
    except ImportError as exc:
        log.warning("run.mcap not written: the %s library is not installed (pip install 'mass-fleet[report]')",
                    (exc.name or "mcap").split(".")[0])
        return False
    return True


_RECORD = struct.Struct("<qHI")
"""A spooled message: log time (ns), topic number, length of the JSON that follows."""


class McapSpool:
    """run.mcap's messages on their way to the file, in two time-ordered temporary spools.

    ``add_states`` and ``add_ticks`` take the run's blocks in time order; :meth:`finish` writes
    ``run.mcap`` from them. The messages and their order are those of sorting all of them by log
    time, stably, in this order: ``/paths``, the trajectory's channels, each agent's ticks (agent 1
    first), the events.
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        self._spools: tuple[IO[bytes], IO[bytes]] = (tempfile.TemporaryFile(dir=path.parent, prefix=".run.mcap."),
                                                     tempfile.TemporaryFile(dir=path.parent, prefix=".run.mcap."))
        self._topic_ids: dict[str, int] = {}
        self._topics: list[str] = []
        self.tick_neighbours: dict[int, list[int]] = {}
        """Agent -> the neighbours its tick schema names, for every agent that has ticks."""
        self.end_ns = 0

    def _spool(self, which: int, messages: list[tuple[int, str, bytes]]) -> None:
        parts = []
        for t_ns, topic, data in messages:
            code = self._topic_ids.get(topic)
            if code is None:
                code = self._topic_ids[topic] = len(self._topics)
                self._topics.append(topic)
            parts += (_RECORD.pack(t_ns, code, len(data)), data)
            self.end_ns = max(self.end_ns, t_ns)
        self._spools[which].write(b"".join(parts))

    def _read(self, which: int) -> Iterator[tuple[int, str, bytes]]:
        fh = self._spools[which]
        fh.flush()
        fh.seek(0)
        while head := fh.read(_RECORD.size):
            t_ns, code, size = _RECORD.unpack(head)
            yield t_ns, self._topics[code], fh.read(size)

    def add_states(self, record: FlightLog, idx: np.ndarray) -> None:
        """The trajectory's channels at the samples ``idx`` of ``record.trajectory`` (a block of the run)."""
        if len(idx):
            self._spool(0, _state_messages(record, idx))

    def add_ticks(self, ticks: dict[int, AgentTicks]) -> None:
        """Every agent's next control ticks (all of them later than those added before)."""
        messages = []
        for i, agent_ticks in sorted(ticks.items()):
            self.tick_neighbours.setdefault(i, sorted(agent_ticks.neighbour_ages_s))
            messages += _tick_messages(i, agent_ticks)
        messages.sort(key=lambda m: m[0])  # stable: at equal times, agent 1 first
        self._spool(1, messages)

    def finish(self, scenario: Any, result: dict[str, Any], path_positions_m: np.ndarray,
               events: list[RunEvent]) -> Path:
        """Write ``run.mcap``: ``/paths`` through ``path_positions_m`` (K, N, 2), the spooled
        messages, the events, ``result`` attached."""
        from mcap.writer import CompressionType, Writer

        agents = path_positions_m.shape[1]
        schemas = {**fox.SCHEMAS, **_own_schemas(agents, self.tick_neighbours, [o.name for o in scenario.obstacles])}
        paths = [(0, "/paths", _dumps(_paths(path_positions_m, float(scenario.fleet.altitude_m))))]
        logs = [(_ns(e.t_s), "/log", _dumps(fox.log_message(_ns(e.t_s), e.level, e.text, e.source))) for e in events]
        end_ns = max([self.end_ns, 0] + [t for t, _, _ in logs])
        with self.path.open("wb") as fh:
            writer = Writer(fh, compression=CompressionType.ZSTD)
            writer.start(profile="", library="mass-fleet")
            schema_ids: dict[str, int] = {}
            channels: dict[str, int] = {}
            for topic, schema_name in _topics(agents, self.tick_neighbours).items():
                if schema_name not in schema_ids:
                    schema_ids[schema_name] = writer.register_schema(
                        schema_name, "jsonschema", fox.schema_bytes(schema_name, schemas[schema_name]))
                channels[topic] = writer.register_channel(topic, "json", schema_ids[schema_name])
            sequence: dict[str, int] = {}
            for t_ns, topic, data in heapq.merge(paths, self._read(0), self._read(1), logs, key=lambda m: m[0]):
                seq = sequence[topic] = sequence.get(topic, -1) + 1
                writer.add_message(channels[topic], log_time=t_ns, data=data, publish_time=t_ns, sequence=seq)
            writer.add_attachment(create_time=end_ns, log_time=end_ns, name="result.json", media_type="application/json",
                                  data=(json.dumps(result, indent=2) + "\n").encode())
            writer.add_metadata("mass_fleet.result", {k: v if isinstance(v, str) else json.dumps(v)
                                                      for k, v in result.items()
                                                      if isinstance(v, (str, int, float, bool)) or v is None})
            writer.finish()
        self.close()
        return self.path

    def close(self) -> None:
        for fh in self._spools:
            fh.close()
