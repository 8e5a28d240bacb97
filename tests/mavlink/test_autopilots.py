"""Autopilot quirks: PX4 custom_mode encoding, ArduPilot mode numbers, arming rules, choice by HEARTBEAT."""

from __future__ import annotations

import pytest

from mass_fleet.mavlink.autopilots import (ArduCopter, ModeKind, Px4, px4_custom_mode, px4_decode, px4_mode_name,
                                           quirks_for)
from mass_fleet.mavlink.errors import UnsupportedAutopilot


@pytest.mark.parametrize(("main", "sub", "value", "name"), [
    (6, 0, 393216, "OFFBOARD"), (4, 3, 50593792, "AUTO.LOITER"), (4, 6, 100925440, "AUTO.LAND"),
    (4, 2, 33816576, "AUTO.TAKEOFF"), (3, 0, 196608, "POSCTL"), (7, 0, 458752, "STABILIZED"),
])
def test_px4_custom_mode_round_trip(main: int, sub: int, value: int, name: str) -> None:
    assert px4_custom_mode(main, sub) == value
    assert px4_decode(value) == (main, sub)
    assert px4_mode_name(value) == name


def test_px4_mode_classification_ignores_the_low_16_bits() -> None:
    px4 = Px4()
    assert px4.is_mode(393216, ModeKind.OFFBOARD) and px4.is_mode(393216 | 0x12, ModeKind.OFFBOARD)
    assert not px4.is_mode(50593792, ModeKind.OFFBOARD)
    assert px4.mode_number(ModeKind.HOLD) == 0x03040000
    assert px4_mode_name(0x00FF0000).startswith("UNKNOWN")


def test_arming_never_forces_on_px4_and_forces_ardupilot_only_when_allowed() -> None:
    assert Px4().arm().params[:2] == (1.0, 0.0)
    with pytest.raises(ValueError, match="forced disarm"):
        Px4().arm(force=True)
    with pytest.raises(ValueError, match="allow_force_arm"):
        ArduCopter().arm(force=True)
    assert ArduCopter(allow_force_arm=True).arm(force=True).params[:2] == (1.0, 2989.0)
    assert ArduCopter().arm().params[:2] == (1.0, 0.0)


def test_profiles_are_chosen_from_heartbeat_autopilot() -> None:
    px4, ap = quirks_for(12), quirks_for(3)
    assert isinstance(px4, Px4) and not px4.needs_takeoff_before_velocity and px4.streams_setpoints_before_mode
    assert isinstance(ap, ArduCopter) and ap.needs_takeoff_before_velocity and not ap.streams_setpoints_before_mode
    assert (ap.mode_number(ModeKind.OFFBOARD), ap.mode_number(ModeKind.HOLD), ap.mode_number(ModeKind.LAND)) == \
        (4, 5, 9)
    assert ap.land().command == 176 and ap.land().params[1] == 9.0
    with pytest.raises(UnsupportedAutopilot) as info:
        quirks_for(8)
    assert info.value.autopilot == 8


def test_speed_limit_params_use_each_autopilots_names_and_units() -> None:
    assert Px4().speed_limit_params(4.0, 2.0) == [("MPC_XY_VEL_MAX", 4.0, 9), ("MPC_ACC_HOR_MAX", 2.0, 9)]
    assert ArduCopter().speed_limit_params(4.0, None) == [("WPNAV_SPEED", 400.0, 9)]
