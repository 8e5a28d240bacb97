"""Pure pieces without sockets: mode encoding, setpoint decoding, scheduler, params, dynamics."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim_vehicles.dynamics import FleetDynamics
from sim_vehicles.params import ParamTable, px4_specs
from sim_vehicles.profiles import ArduCopterProfile, Px4Profile
from sim_vehicles.setpoints import SetpointError, decode_local_ned
from sim_vehicles.telemetry import StreamScheduler


def test_that_px4_modes_encode_like_px4_custom_mode_h() -> None:
    p = Px4Profile()
    assert (p.OFFBOARD, p.HOLD, p.LAND, p.TAKEOFF) == (393216, 50593792, 100925440, 33816576)
    assert p.decode_set_mode(129, p.command_mode(6, 0)) == p.OFFBOARD
    assert p.decode_set_mode(0, p.command_mode(6, 0)) is None  # CUSTOM_MODE_ENABLED missing
    assert (p.base_mode(p.HOLD, False), p.base_mode(p.HOLD, True), p.base_mode(p.OFFBOARD, True)) == (29, 157, 145)
    a = ArduCopterProfile()
    assert (a.autopilot_type, a.OFFBOARD, a.base_mode(4, False), a.force_arm_value) == (3, 4, 89, 2989.0)


def test_that_masks_turn_ignored_fields_into_nan_and_body_ned_rotates() -> None:
    ref = decode_local_ned(2503, 1, (9, 9, 9), (1, 2, 3), (7, 7, 7), 0.5, 0.1, 0.0)
    assert np.isnan(ref.pos).all() and np.isnan(ref.acc).all() and list(ref.vel) == [1, 2, 3]
    assert ref.yaw == 0.5 and math.isnan(ref.yaw_rate) and ref.kind == "velocity"
    body = decode_local_ned(1479, 8, (0, 0, 0), (1, 0, 0), (0, 0, 0), 0.0, 0.0, math.pi / 2)
    assert body.vel == pytest.approx([0.0, 1.0, 0.0])
    partial = decode_local_ned((1 << 3) | (1 << 4) | (0b111 << 6) | 3072, 1, (1, 2, 3), (4, 5, 6), (0, 0, 0), 0, 0, 0)
    assert list(np.isnan(partial.vel)) == [True, True, False] and partial.pos[0] == 1.0
    for mask, frame in ((3135 | 0, 7), (0xC3F & ~0x1C0 | 512, 1)):
        with pytest.raises(SetpointError):
            decode_local_ned(mask, frame, (0, 0, 0), (0, 0, 0), (1, 0, 0), 0, 0, 0)
    with pytest.raises(SetpointError):
        decode_local_ned(2503, 1, (0, 0, 0), (math.inf, math.nan, 3e38), (0, 0, 0), 0, 0, 0)


def test_that_the_scheduler_emits_once_per_dividing_step_on_an_integer_grid() -> None:
    s = StreamScheduler({32: 30.0})
    s.set_interval(32, 10_000, 0)
    assert [len(s.due(t)) for t in range(10_000, 1_000_001, 10_000)] == [1] * 100
    s.set_interval(32, 5_000, 1_000_000)
    assert s.due(1_010_000) == [32] and s.due(1_010_000) == []
    s.set_interval(32, -1, 0)
    assert s.due(10**9) == []


def test_that_px4_int_params_go_bytewise_and_come_back() -> None:
    t = ParamTable(px4_specs(3), bytewise_ints=True)
    wire, kind = t.encode("MAV_SYS_ID")
    assert kind == 6 and wire != 3.0
    assert t.decode("MAV_SYS_ID", wire, 6) == 3.0 and t.decode("MAV_SYS_ID", 5.0, 9) == 5.0
    assert not t.set("COM_OF_LOSS_T", math.nan) and t.set("COM_OF_LOSS_T", 0.3) and t.get("COM_OF_LOSS_T") == 0.3


def test_that_limits_bind_and_the_ground_holds() -> None:
    d = FleetDynamics(2)
    d.active[:] = True
    d.pos_m[:, 2] = -10.0
    d.set_reference(0, np.full(3, np.nan), np.array([50.0, 0.0, 0.0]), np.full(3, np.nan), math.nan, math.nan, 0)
    d.set_reference(1, np.full(3, np.nan), np.array([0.0, 0.0, 20.0]), np.full(3, np.nan), math.nan, math.nan, 0)
    for k in range(2500):
        d.step(k * 4000, 4000)
    assert d.vel_m_s[0, 0] == pytest.approx(12.0) and np.max(np.abs(d.acc_m_s2[:, 0:2])) <= 5.0 + 1e-9
    assert d.pos_m[1, 2] == 0.0 and d.vel_m_s[1, 2] == 0.0  # landed at 1.5 m/s max descent, then stopped
