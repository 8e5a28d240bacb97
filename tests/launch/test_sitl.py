"""`mass-fleet sitl`: launch lines whose ports, ids and spawn points match PROTOCOL.md 4 and 5."""

from __future__ import annotations

import math
import subprocess
import sys

import yaml

from helpers import REPO, SCENARIOS
from mass_fleet.config import build, load_scenario
from mass_fleet.launch.sitl import (ARDUPILOT_HOME, ARDUPILOT_SERIAL0_BASE, EARTH_RADIUS_M, PX4_API_LOCAL_BASE,
                                    PX4_API_REMOTE_BASE, ardupilot_plan, px4_plan)


def test_that_px4_instance_i_is_agent_i_at_its_start_point_in_gazebo_enu():
    scenario = load_scenario(SCENARIOS / "static.yaml")
    plan = px4_plan(scenario)
    # agent 3 starts 2.5 m north, 4.33 m east: Gazebo's ENU pose is "east,north"
    assert plan.commands[2].endswith("./build/px4_sitl_default/bin/px4 -i 3")
    assert 'PX4_GZ_MODEL_POSE="4.330,2.500"' in plan.commands[2]
    assert plan.urls[:2] == [f"udpin://127.0.0.1:{PX4_API_REMOTE_BASE + 1}", f"udpin://127.0.0.1:{PX4_API_REMOTE_BASE + 2}"]


def test_that_px4_instances_above_nine_are_dialled_on_their_own_api_port():
    # given a 19-agent fleet: PX4 sends instances > 9 to the shared port 14549
    plan = px4_plan(load_scenario(SCENARIOS / "hex" / "hex_19.yaml"))
    assert plan.urls[8] == f"udpin://127.0.0.1:{PX4_API_REMOTE_BASE + 9}"
    assert plan.urls[9] == f"udpout://127.0.0.1:{PX4_API_LOCAL_BASE + 10}"
    assert plan.urls[18] == f"udpout://127.0.0.1:{PX4_API_LOCAL_BASE + 19}"


def test_that_ardupilot_instance_i_minus_1_is_agent_i_on_serial0_at_its_start_point():
    scenario = load_scenario(SCENARIOS / "static.yaml")
    plan = ardupilot_plan(scenario)
    assert plan.urls[0] == f"tcp://127.0.0.1:{ARDUPILOT_SERIAL0_BASE}"
    assert plan.urls[6] == f"tcp://127.0.0.1:{ARDUPILOT_SERIAL0_BASE + 60}"
    assert "-I 1 --sysid 2 --no-mavproxy" in plan.commands[1]
    # agent 2 starts 5 m north of agent 1: the same longitude, 5 m of latitude further
    lat, lon = (float(x) for x in plan.commands[1].split("--custom-location=")[1].split(",")[:2])
    north = math.radians(lat - ARDUPILOT_HOME[0]) * EARTH_RADIUS_M
    assert abs(north - build.start_positions(scenario)[1][0]) < 0.01 and abs(lon - ARDUPILOT_HOME[1]) < 1e-7


def test_that_the_printed_vehicles_section_loads_into_the_scenario(tmp_path):
    # given what `mass-fleet sitl ardupilot` prints
    out = subprocess.run([sys.executable, "-m", "mass_fleet", "sitl", "ardupilot", str(SCENARIOS / "static.yaml")],
                         cwd=REPO, capture_output=True, text=True, check=True).stdout
    section = out.split("# then, in the scenario's fleet section:\n")[1].split("\n\n")[0]
    # when it is pasted into the scenario's fleet section
    doc = yaml.safe_load((SCENARIOS / "static.yaml").read_text())
    doc["fleet"].update(yaml.safe_load(section))
    path = tmp_path / "sitl.yaml"
    path.write_text(yaml.safe_dump(doc))
    # then the scenario validates with one URL per agent
    assert load_scenario(path).fleet.vehicles.urls == ardupilot_plan(load_scenario(SCENARIOS / "static.yaml")).urls
