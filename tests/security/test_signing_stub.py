"""A signed sim-vehicles accepts only signed setpoints and commands (PX4 >= 1.17), and counts the rest.

The vehicle runs in-process on the external clock; the companion is a pymavlink client that
signs with the fleet key; attackers send to the vehicle's API port unsigned or with another key.
"""

from __future__ import annotations

import os
from collections.abc import Iterator

import pytest
from pymavlink.dialects.v20 import common as mavlink

from mass_fleet.security import FleetSecrets
from security_helpers import (MASK_VEL_YAW, Harness, MavClient, airborne_offboard, attacker, counter, sign_with,
                              wait_state)

PX4_HOLD = (3 << 24) | (4 << 16)
PX4_OFFBOARD = 6 << 16
STEP_US = 10_000


@pytest.fixture
def signed(fleet_secrets: FleetSecrets) -> Iterator[Harness]:
    """One PX4 vehicle with the fleet key; its companion (``h.c``) signs with the same key."""
    h = Harness(1, signing_key_file=str(fleet_secrets.signing_key_file))
    sign_with(h.c, fleet_secrets.signing_key().key)
    yield h
    h.close()


def _velocity_setpoint(client: MavClient, vn: float) -> None:
    client.setpoint(MASK_VEL_YAW, vel=(vn, 0.0, 0.0))


def test_that_unsigned_and_wrongly_signed_setpoints_change_nothing_and_signed_ones_do(signed: Harness) -> None:
    # given the signed companion flying the vehicle in OFFBOARD, holding still at 10 m
    h = signed
    airborne_offboard(h)
    for _ in range(10):
        _velocity_setpoint(h.c, 0.0)
        h.step(STEP_US, [1])
    unsigned, wrong_key = attacker(h), attacker(h, key=os.urandom(32), sysid=67)
    # when for 0.5 s both attackers command 5 m/s north right after every companion hold setpoint
    for _ in range(50):
        _velocity_setpoint(h.c, 0.0)
        _velocity_setpoint(unsigned, 5.0)
        _velocity_setpoint(wrong_key, 5.0)
        h.step(STEP_US, [1])
    # then every attacker frame was dropped and counted, and the vehicle did not move
    state = wait_state(h, "100 rejects", lambda s: s["signing"]["rejected"] == 100)
    assert counter(state, "rx_rejected_unsigned") == 50
    assert counter(state, "rx_rejected_bad_signature") == 50
    assert state["mode"] == "OFFBOARD" and state["armed"]
    assert abs(state["vn"]) < 1e-6 and abs(state["ve"]) < 1e-6
    assert state["signing"] == {"enabled": True, "rejected": 100}
    # and the same setpoint, signed by the companion, does move it (so the check above can fail)
    for _ in range(50):
        _velocity_setpoint(h.c, 5.0)
        h.step(STEP_US, [1])
    moved = h.state()
    assert moved["vn"] > 2.0, moved  # 2.5 m/s: 0.5 s at MPC_ACC_HOR_MAX
    assert moved["signing"]["rejected"] == 100


def test_that_unsigned_arm_and_mode_commands_are_dropped_without_an_answer(signed: Harness) -> None:
    # given a disarmed vehicle in Hold, and an attacker that has not been heard yet
    h = signed
    before = h.state()
    assert before["mode"] == "AUTO_LOITER" and not before["armed"]
    intruder = attacker(h)
    wrong_key = attacker(h, key=os.urandom(32), sysid=67)
    # when it sends arm, OFFBOARD (as a command and as SET_MODE) and a parameter change, unsigned,
    # and arm once more with a wrong key
    intruder.send(mavlink.MAVLink_command_long_message(1, 1, 400, 0, 1, 21196, 0, 0, 0, 0, 0))
    intruder.send(mavlink.MAVLink_command_long_message(1, 1, 176, 0, 1, 6, 0, 0, 0, 0, 0))
    intruder.send(mavlink.MAVLink_set_mode_message(1, 1, PX4_OFFBOARD))
    intruder.send(mavlink.MAVLink_param_set_message(1, 1, b"COM_OF_LOSS_T", 99.0, 9))
    wrong_key.send(mavlink.MAVLink_command_long_message(1, 1, 400, 0, 1, 21196, 0, 0, 0, 0, 0))
    # then all five are counted as rejected and nothing changed
    state = wait_state(h, "5 rejects", lambda s: s["signing"]["rejected"] == 5)
    assert counter(state, "rx_rejected_unsigned") == 4 and counter(state, "rx_rejected_bad_signature") == 1
    assert not state["armed"] and state["custom_mode"] == PX4_HOLD and counter(state, "commands") == 0
    assert h.ctl.call("state")["counters"].get("commands", 0) == 0
    # and nobody got an answer (the attackers are not even peers of the link)
    h.step(STEP_US)
    assert intruder.drain() == [] and wrong_key.drain() == []
    assert [m for m in h.c.drain() if m.get_type() in ("COMMAND_ACK", "PARAM_VALUE")] == []
    # and the signed companion's arm is accepted (so the check above can fail)
    assert h.c.command(400, 1).result == mavlink.MAV_RESULT_ACCEPTED
    assert h.state()["armed"]


def test_that_allow_listed_messages_pass_unsigned(signed: Harness) -> None:
    # given a signed vehicle and an unsigned ground station
    h = signed
    gcs = attacker(h, sysid=255)
    # when it sends a HEARTBEAT and an ADSB_VEHICLE, unsigned
    gcs.send(mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))
    gcs.send(mavlink.MAVLink_adsb_vehicle_message(1, 0, 0, 0, 0, 0, 0, 0, b"TEST", 1, 0, 0, 0))
    # then both are accepted, none rejected, and the station became a peer: it gets the telemetry
    state = wait_state(h, "2 unsigned accepted", lambda s: counter(s, "rx_accepted_unsigned") == 2)
    assert state["signing"]["rejected"] == 0
    h.step(100_000)
    assert gcs.wait("LOCAL_POSITION_NED").get_srcSystem() == 1
    gcs.close()


def test_that_a_replayed_frame_is_refused_and_a_forged_future_timestamp_locks_nobody_out(signed: Harness) -> None:
    # given one signed setpoint frame of the companion, delivered once
    h = signed
    frame = mavlink.MAVLink_set_position_target_local_ned_message(
        0, 1, 1, 1, MASK_VEL_YAW, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0).pack(h.c.mav)
    h.c.send_raw(frame)
    wait_state(h, "the setpoint", lambda s: s["setpoints"] == 1)
    # when it is replayed, and a forged frame claims the companion's stream with a far-future timestamp
    h.c.send_raw(frame)
    forged = bytearray(frame)
    forged[-12:-6] = (2**47).to_bytes(6, "little")
    h.c.send_raw(bytes(forged))
    # then both are refused
    state = wait_state(h, "2 rejects", lambda s: counter(s, "rx_rejected_bad_signature") == 2)
    assert state["setpoints"] == 1
    # and the companion's next signed setpoint still counts (pymavlink's own check would now refuse it)
    _velocity_setpoint(h.c, 0.0)
    state = wait_state(h, "the next setpoint", lambda s: s["setpoints"] == 2)
    assert state["signing"]["rejected"] == 2


def test_that_without_a_key_everything_is_accepted_as_before() -> None:
    # given a vehicle without a signing key
    h = Harness(1)
    try:
        # when an unsigned client sends a setpoint
        _velocity_setpoint(h.c, 0.0)
        # then it is accepted, and signing shows as off
        state = wait_state(h, "the setpoint", lambda s: s["setpoints"] == 1)
        assert state["signing"] == {"enabled": False, "rejected": 0}
    finally:
        h.close()


def test_that_setup_signing_enables_signing_only_while_off_and_never_while_armed(fleet_secrets: FleetSecrets) -> None:
    # given an unsigned vehicle and the fleet key
    h = Harness(1)
    try:
        key = fleet_secrets.signing_key().key
        # when the companion provisions the key with an unsigned SETUP_SIGNING (allowed: signing is off)
        h.c.send(mavlink.MAVLink_setup_signing_message(1, 1, list(key), 0))
        assert h.c.wait("STATUSTEXT").text == "MAVLink signing enabled"
        # then unsigned setpoints are refused, signed ones accepted
        _velocity_setpoint(h.c, 0.0)
        wait_state(h, "1 reject", lambda s: s["signing"] == {"enabled": True, "rejected": 1})
        sign_with(h.c, key)
        _velocity_setpoint(h.c, 0.0)
        wait_state(h, "the signed setpoint", lambda s: s["setpoints"] == 1)
        # and an unsigned attempt to disable it is refused
        attacker(h).send(mavlink.MAVLink_setup_signing_message(1, 1, [0] * 32, 0))
        wait_state(h, "2 rejects", lambda s: s["signing"]["rejected"] == 2)
        # when the signed companion disables it while armed, it is refused; disarmed, it works
        assert h.c.command(400, 1).result == mavlink.MAV_RESULT_ACCEPTED
        h.c.send(mavlink.MAVLink_setup_signing_message(1, 1, [0] * 32, 0))
        assert h.c.wait("STATUSTEXT").text == "SETUP_SIGNING rejected: vehicle armed"
        assert h.state()["signing"]["enabled"]
        assert h.c.command(400, 0).result == mavlink.MAV_RESULT_ACCEPTED
        h.c.send(mavlink.MAVLink_setup_signing_message(1, 1, [0] * 32, 0))
        assert h.c.wait("STATUSTEXT").text == "MAVLink signing disabled"
        assert not h.state()["signing"]["enabled"]
    finally:
        h.close()
