"""ArduCopter profile: autopilot 3, Copter modes, GUIDED takeoff-before-velocity, GUID_TIMEOUT, 2989."""

from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import common as mavlink

GUIDED, LAND = 4, 9


@pytest.fixture
def ap(make_sim):
    return make_sim(1, autopilot="ardupilot", ekf_delay_s=1.0)


def test_that_ardupilot_heartbeat_and_modes_use_copter_numbers(ap) -> None:
    assert ap.c.command(176, 1, GUIDED).result == mavlink.MAV_RESULT_TEMPORARILY_REJECTED  # no EKF yet
    ap.step(1_000_000)
    hb = ap.c.wait("HEARTBEAT")
    assert hb.autopilot == 3 and hb.custom_mode == 0 and hb.base_mode == 81  # STABILIZE, disarmed
    assert ap.c.command(176, 1, GUIDED).result == 0
    assert ap.c.wait("HEARTBEAT").custom_mode == GUIDED


def test_that_ardupilot_refuses_to_arm_before_ekf_unless_forced_with_2989(ap) -> None:
    c = ap.c
    assert c.command(400, 1).result == mavlink.MAV_RESULT_TEMPORARILY_REJECTED
    assert "PreArm" in c.wait("STATUSTEXT").text
    assert c.command(400, 1, 21196).result == mavlink.MAV_RESULT_TEMPORARILY_REJECTED  # 21196 is not force-arm
    assert c.command(400, 1, 2989).result == 0


def test_that_guided_velocity_needs_takeoff_and_stops_after_guid_timeout(ap) -> None:
    c = ap.c
    ap.run_s(1.0, 100_000)
    assert c.command(176, 1, GUIDED).result == 0
    assert c.command(400, 1).result == 0
    for _ in range(10):
        c.setpoint(3527, vel=(1.0, 0, 0))
        ap.step(100_000, [1])
    s = ap.state()
    assert s["vn"] == 0.0 and s["d"] == 0.0  # landed: ignored, like ArduCopter
    assert s["counters"]["setpoint_ignored_landed"] == 10
    assert c.command(22, 0, 0, 0, 0, 0, 0, 5.0).result == 0
    for _ in range(100):
        ap.step(100_000)
        if ap.state()["d"] < -4.95:
            break
    for _ in range(20):
        c.setpoint(3527, vel=(1.0, 0, 0))
        ap.step(100_000, [1])
    assert ap.state()["vn"] == pytest.approx(1.0, abs=0.02)
    ap.run_s(2.9, 100_000)
    assert ap.state()["vn"] == pytest.approx(1.0, abs=0.02)  # still inside GUID_TIMEOUT = 3 s
    ap.run_s(1.5, 100_000)
    s = ap.state()
    assert abs(s["vn"]) < 0.05 and s["mode"] == "GUIDED"


def test_that_ardupilot_disarms_when_no_takeoff_follows_arming(ap) -> None:
    ap.run_s(1.0, 100_000)
    assert ap.c.command(176, 1, GUIDED).result == 0
    assert ap.c.command(400, 1).result == 0
    ap.run_s(9.9, 100_000)
    assert ap.state()["armed"]
    ap.run_s(0.2, 100_000)
    assert not ap.state()["armed"]


def test_that_ardupilot_int_params_are_c_cast(ap) -> None:
    ap.c.send(mavlink.MAVLink_param_request_read_message(1, 1, b"DISARM_DELAY", -1))
    pv = ap.c.wait("PARAM_VALUE")
    assert pv.param_value == 10.0 and pv.param_type == mavlink.MAV_PARAM_TYPE_INT32
