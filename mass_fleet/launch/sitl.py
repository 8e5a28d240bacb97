"""The exact SITL launch lines and ``fleet.vehicles`` section for a scenario (``mass-fleet sitl``).

One SITL instance per agent, each booted under its agent's start point, so its LOCAL_NED origin
is there and ``fleet.vehicles.origins_m`` can stay out. Port and id conventions
(PROTOCOL.md sections 4 and 5):

* PX4 (Gazebo, PX4 >= 1.14): agent i is ``px4 -i i``: MAV_SYS_ID i+1, API link sent to UDP
  14540+i (``udpin://127.0.0.1:14540+i``). PX4 sends every instance above 9 to 14549, so from
  agent 10 on the companion dials PX4's own API port 14580+i instead (``udpout://``; PX4 answers
  the first peer it hears). Gazebo's world is ENU: ``PX4_GZ_MODEL_POSE="east,north"``.
* ArduCopter (``sim_vehicle.py``): agent i is instance I = i-1 with SYSID_THISMAV i; the
  companion connects to SERIAL0, TCP 5760+10 I, with no MAVProxy in between (MAVProxy's periodic
  REQUEST_DATA_STREAM would override the companion's telemetry rates). The start point becomes a
  ``--custom-location`` offset from ``home``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from mass_fleet.config import build
from mass_fleet.config.models import Scenario

EARTH_RADIUS_M = 6_378_137.0
PX4_HOME = (47.397742, 8.545594, 488.0)
"""PX4 SITL's default home (Zurich); also the stubs'."""
ARDUPILOT_HOME = (-35.363261, 149.165230, 584.0)
"""ArduPilot SITL's default home (CMAC)."""
PX4_API_REMOTE_BASE = 14540
"""PX4 instance i sends its API link to this + i (instances above 9 all to this + 9)."""
PX4_API_LOCAL_BASE = 14580
"""PX4 instance i binds its API link on this + i."""
ARDUPILOT_SERIAL0_BASE = 5760
"""ArduPilot SITL instance I serves SERIAL0 on TCP this + 10 I."""


@dataclass(frozen=True)
class SitlPlan:
    commands: list[str]
    """One shell line per agent, agent 1 first, each for its own terminal."""
    urls: list[str]
    """``fleet.vehicles.urls``, in agent order."""

    def vehicles_yaml(self, autopilot_comment: str) -> str:
        lines = [f"  vehicles:                     # {autopilot_comment}", "    urls:"]
        lines += [f"      - {url}" for url in self.urls]
        return "\n".join(lines)


def px4_plan(scenario: Scenario, model: str = "gz_x500", autostart: int = 4001) -> SitlPlan:
    commands, urls = [], []
    for i, (north, east) in enumerate(build.start_positions(scenario), start=1):
        commands.append(f'PX4_SYS_AUTOSTART={autostart} PX4_SIM_MODEL={model} PX4_GZ_MODEL_POSE="{east:.3f},{north:.3f}" '
                        f"./build/px4_sitl_default/bin/px4 -i {i}")
        urls.append(f"udpin://127.0.0.1:{PX4_API_REMOTE_BASE + i}" if i <= 9
                    else f"udpout://127.0.0.1:{PX4_API_LOCAL_BASE + i}")
    return SitlPlan(commands, urls)


def ardupilot_plan(scenario: Scenario, home: tuple[float, float, float] = ARDUPILOT_HOME) -> SitlPlan:
    commands, urls = [], []
    lat0, lon0, alt = home
    for i, (north, east) in enumerate(build.start_positions(scenario), start=1):
        lat = lat0 + math.degrees(north / EARTH_RADIUS_M)
        lon = lon0 + math.degrees(east / (EARTH_RADIUS_M * math.cos(math.radians(lat0))))
        instance = i - 1
        commands.append(f"Tools/autotest/sim_vehicle.py -v ArduCopter -I {instance} --sysid {i} --no-mavproxy "
                        f"--custom-location={lat:.7f},{lon:.7f},{alt:g},0")
        urls.append(f"tcp://127.0.0.1:{ARDUPILOT_SERIAL0_BASE + 10 * instance}")
    return SitlPlan(commands, urls)
