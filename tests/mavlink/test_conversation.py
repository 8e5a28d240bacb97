"""The stub's profiles hold the same conversation as the real autopilots they stand for.

``conversation.converse`` runs one bring-up-and-fly script; the real side was recorded from real
SITL binaries into ``fixtures/`` (``MASS_FLEET_RECORD=1`` with the binary set records it again), so
CI compares the stub with them without any binary. Where a real binary is given, it is compared
with its own recording too: the fixture is what that autopilot did, not what we wish it did.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from conversation import compare, converse
from mass_fleet.mavlink.vehicle import VehicleClient
from helpers import free_udp_port
from sitl_helpers import running_sitl
from stub_process import Stub

pytestmark = pytest.mark.slow
FIXTURES = Path(__file__).resolve().parent / "fixtures"
SCENARIO = Path(__file__).resolve().parents[1] / "system" / "small_fleet.yaml"
RECORDED = {"ardupilot": FIXTURES / "conversation-arducopter-sitl.json", "px4": FIXTURES / "conversation-px4-sih.json"}
STUB_ARGS = {"ardupilot": ("--autopilot", "ardupilot", "--ekf-delay-s", "20"), "px4": ("--ekf-delay-s", "3")}
"""Boots shortened (ArduCopter: checks at 2 s, arming at 20 s; PX4: arming at 3 s): the script
compares what happens, not when."""


EXPLAINED = {
    "ardupilot": {},
    "px4": {
        "after_setpoints_stopped_5_s": "PX4 main without an RC link falls from Hold on to its RC-loss action "
                                       "(NAV_RCL_ACT: Return); the stub stays in Hold, as COM_OBL_RC_ACT=5 with "
                                       "COM_RCL_EXCEPT=6 (Hold and Offboard exempt) makes a real PX4 do",
        "after_landing": "PX4 main reports the mode it was in before the landing once disarmed; the stub stays in "
                         "AUTO.LAND (the companion reads only the armed state)",
        "velocity_1_m_s_north_after_4_s": "PX4 SIH has drag (SIH_KDV 1 /s) that its velocity integrator removes "
                                          "slowly; the stub's vehicles are ideal double integrators "
                                          "(docs/autopilots.md)",
    },
}
"""Each difference between a stub profile and its real autopilot, with why it is left (docs/sim_vehicles.md)."""


def _recorded(autopilot: str) -> dict:
    return json.loads(RECORDED[autopilot].read_text())


@pytest.mark.background  # a conversation on the wall clock: tests/background_tests.py
@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_that_the_stub_converses_like_the_real_autopilot(autopilot: str) -> None:
    port = free_udp_port()
    client = VehicleClient(f"udpin://127.0.0.1:{port}")
    try:
        with Stub.single(port, "--start", "0,0", *STUB_ARGS[autopilot]):
            stub = converse(client)
    finally:
        client.close()
    differences = compare(stub, _recorded(autopilot))
    assert {d.split(":")[0] for d in differences} == set(EXPLAINED[autopilot]), differences


@pytest.mark.sitl
@pytest.mark.timeout(600)
@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_that_the_real_autopilot_converses_as_recorded(tmp_path, autopilot) -> None:  # noqa: ANN001
    with running_sitl(autopilot, SCENARIO, tmp_path, count=1) as (sitl,):
        client = VehicleClient(sitl.spec.url)
        try:
            real = converse(client)
        finally:
            client.close()
    if os.environ.get("MASS_FLEET_RECORD"):
        RECORDED[autopilot].write_text(json.dumps(real, indent=2, sort_keys=True) + "\n")
    assert compare(real, _recorded(autopilot)) == []
