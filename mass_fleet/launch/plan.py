"""What one fleet run is: ports, fleet id, paths, and the command line of every child.

Pure: nothing here opens a socket or starts a process. :class:`FleetCommands` turns a
:class:`FleetPlan` into argv lists; the supervisor takes it as an injected factory, so tests can
swap any child for a small fake script while the rest of the run stays real.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from mass_fleet.config import build
from mass_fleet.config.models import Scenario
from mass_fleet.security.keyfile import KEY_FILE_NAME

FleetClock = Literal["realtime", "lockstep"]
VehicleSource = Literal["stubs", "external", "ardupilot-sitl", "px4-sitl"]
"""``stubs``: start ``sim-vehicles``; ``external``: start none, fly what ``fleet.vehicles.urls`` names;
``ardupilot-sitl`` / ``px4-sitl``: start one real SITL per agent (``--sitl-binary``) and fly those."""
SITL_SOURCES = ("ardupilot-sitl", "px4-sitl")

SIM_CLOCK: dict[str, str] = {"realtime": "realtime", "lockstep": "external"}
"""``sim-vehicles --clock`` for each fleet clock: in lockstep the world steps the vehicles."""


@dataclass(frozen=True)
class FleetPlan:
    """Everything the children's command lines are built from."""

    fleet: str
    zenoh_endpoint: str
    """``tcp/127.0.0.1:PORT`` of the supervisor's in-process router."""
    clock: FleetClock
    scenario_path: Path
    overrides: tuple[str, ...]
    agent_count: int
    spawns_m: tuple[tuple[float, float], ...]
    """Spawn (north, east) of agent i+1's vehicle, metres from home = the scenario origin."""
    api_base_port: int
    """Vehicle of agent i streams to ``127.0.0.1:(api_base_port + i - 1)``, where agent i listens."""
    out_dir: Path
    python: str = sys.executable
    vehicles: VehicleSource = "stubs"
    external_urls: tuple[str, ...] = ()
    """Any vehicles but the stubs: agent i's vehicle is ``external_urls[i-1]`` (``fleet.vehicles.urls``,
    or the SITL instances ``up`` started)."""
    stub_autopilot: str = "px4"
    """Profile of the built-in stubs (``fleet.vehicles.autopilot``)."""
    stub_response: str = "ideal"
    """Response of the built-in stubs (``fleet.vehicles.response``)."""
    secrets_dir: Path | None = None
    """Fleet secrets (mass-fleet keygen): signed MAVLink and authenticated Zenoh; None = neither."""
    rt_priority: int = 0
    """The companions' SCHED_FIFO priority in realtime flight (0: normal scheduling)."""
    speedup: float | None = None
    """Lockstep: the world holds the flight to at most this many times real time; None: as fast as it goes."""
    gcs: tuple[str, int] | None = None
    """(host, port) every vehicle's GCS link sends to, as PX4 SITL sends to 14550; None: no GCS link."""
    zenoh_config: Path | None = None
    """The user's zenoh config file the world's and the companions' sessions are built on; None: none."""

    def vehicle_url(self, agent_id: int) -> str:
        """The MAVLink URL agent ``agent_id`` (1-based) connects to."""
        if self.vehicles != "stubs":
            return self.external_urls[agent_id - 1]
        return f"udpin://127.0.0.1:{self.api_base_port + agent_id - 1}"

    def agent_tlog(self, agent_id: int) -> Path:
        """External vehicles: the companion keeps the tlog (the stubs keep their own otherwise)."""
        return self.tlog_dir / f"agent-{agent_id}.api.tlog"

    def agent_ticks_log(self, agent_id: int) -> Path:
        """What the companion's law saw and sent, tick by tick (agent/tick_log.py)."""
        return self.log_dir / f"agent-{agent_id}.ticks.csv"

    @property
    def log_dir(self) -> Path:
        return self.out_dir / "logs"

    @property
    def tlog_dir(self) -> Path:
        return self.out_dir / "tlogs"

    @property
    def truth_log(self) -> Path:
        return self.out_dir / "truth.csv"

    @property
    def world_json(self) -> Path:
        return self.out_dir / "world.json"


def parse_gcs_url(url: str) -> tuple[str, int]:
    """``udpout://HOST:PORT`` (QGroundControl and MAVProxy listen on UDP 14550) as (host, port).

    HOST must be one address: a wildcard, multicast or broadcast address is refused, as for Zenoh.
    """
    from mass_fleet.addresses import not_one_address
    from mass_fleet.mavlink.urls import parse_vehicle_url

    try:
        parsed = parse_vehicle_url(url)
    except ValueError as err:
        raise ValueError(f"ground station URL {url!r} must be udpout://HOST:PORT ({err})") from None
    if parsed.scheme != "udpout":
        raise ValueError(f"ground station URL {url!r} must be udpout://HOST:PORT (where the GCS listens)")
    if (why := not_one_address(parsed.host)) is not None:
        raise ValueError(f"ground station URL {url!r} is {why}: give the one address of the ground station")
    return parsed.host, parsed.port


def spawn_positions(scenario: Scenario) -> tuple[tuple[float, float], ...]:
    """Where agent i's vehicle boots, in the fleet frame: under its release point
    ``start_m + formation_m[i]`` unless ``fleet.vehicles.origins_m`` says otherwise."""
    return tuple((float(n), float(e)) for n, e in build.vehicle_origins(scenario))


SIM_VEHICLES_MAIN = ("-m", "sim_vehicles")
"""How the vehicles process is started: ``python -m sim_vehicles`` (the ``sim-vehicles`` command)."""


def _pair(value: tuple[float, float]) -> str:
    return f"{value[0]:g},{value[1]:g}"


def _set_args(overrides: Sequence[str]) -> list[str]:
    return [arg for override in overrides for arg in ("--set", override)]


def _secrets_args(plan: FleetPlan) -> list[str]:
    return ["--secrets", str(plan.secrets_dir)] if plan.secrets_dir else []


def _zenoh_config_args(plan: FleetPlan) -> list[str]:
    return ["--zenoh-config", str(plan.zenoh_config)] if plan.zenoh_config else []


class FleetCommands:
    """The real children: ``sim_vehicles.cli``, ``mass_fleet.cli world`` and ``mass_fleet.cli agent``.

    Every command starts with this interpreter, never via PATH: ``[python, "-m", "mass_fleet.cli", ...]``
    and ``[python, *SIM_VEHICLES_MAIN, ...]``. Values that may be
    negative are passed as ``--opt=value`` so that click does not read them as options.
    """

    def sim_vehicles(self, plan: FleetPlan) -> list[str]:
        return [
            plan.python, *SIM_VEHICLES_MAIN,
            "--count", str(plan.agent_count), "--autopilot", plan.stub_autopilot, "--response", plan.stub_response,
            "--api-port", str(plan.api_base_port), "--api-bind-port", "0",
            *(["--gcs-host", plan.gcs[0], "--gcs-port", str(plan.gcs[1]), "--gcs-bind-port", "0"]
              if plan.gcs else ["--gcs-port", "0"]),
            "--sysid-base", "1",
            *[f"--start={_pair(s)}" for s in plan.spawns_m],
            "--clock", SIM_CLOCK[plan.clock], "--control-port", "0",
            "--tlog", str(plan.tlog_dir), "--truth-log", str(plan.truth_log),
            *(["--signing-key", str(plan.secrets_dir / KEY_FILE_NAME)] if plan.secrets_dir else []),
        ]

    def world(self, plan: FleetPlan, vehicles_control: str | None) -> list[str]:
        control = [] if vehicles_control is None else ["--vehicles-control", vehicles_control]
        return [
            plan.python, "-m", "mass_fleet.cli", "world", str(plan.scenario_path),
            "--fleet", plan.fleet, "--zenoh", plan.zenoh_endpoint, *_zenoh_config_args(plan), "--clock", plan.clock,
            *control, "--out", str(plan.out_dir),
            *(["--speedup", f"{plan.speedup:g}"] if plan.speedup is not None else []),
            *_set_args(plan.overrides), *_secrets_args(plan),
        ]

    def agent(self, plan: FleetPlan, agent_id: int) -> list[str]:
        return [
            plan.python, "-m", "mass_fleet.cli", "agent", str(plan.scenario_path),
            "--id", str(agent_id), "--fleet", plan.fleet, "--zenoh", plan.zenoh_endpoint, *_zenoh_config_args(plan),
            "--vehicle", plan.vehicle_url(agent_id), "--clock", plan.clock,
            f"--spawn={_pair(plan.spawns_m[agent_id - 1])}",
            *(["--tlog", str(plan.agent_tlog(agent_id))] if plan.vehicles != "stubs" else []),
            "--ticks-log", str(plan.agent_ticks_log(agent_id)),
            *(["--rt-priority", str(plan.rt_priority)] if plan.rt_priority else []),
            *(["--stub-vehicle"] if plan.vehicles == "stubs" and plan.stub_response == "ideal" else []),
            *_set_args(plan.overrides), *_secrets_args(plan),
        ]
