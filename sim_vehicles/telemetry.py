"""Telemetry: PX4's default stream rates, an integer-microsecond scheduler, message builders.

Rates are PX4 `configure_streams_to_default` (PROTOCOL.md 2.2): ONBOARD for the API link,
NORMAL for the GCS link (the SITL GCS 50 Hz overrides are left out to keep CPU per vehicle
low). Due times sit on the grid k*interval in sim microseconds, and a stream emits at most once
per scheduler call, so a message whose interval divides the lockstep step emits exactly once
per step and nothing drifts.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from sim_vehicles.autopilot import Autopilot
from sim_vehicles.dynamics import FleetDynamics

EARTH_RADIUS_M = 6378137.0
M = mavlink
ONBOARD_RATES_HZ: dict[int, float] = {
    M.MAVLINK_MSG_ID_HEARTBEAT: 1.0, M.MAVLINK_MSG_ID_ATTITUDE: 100.0, M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 50.0,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 30.0, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 50.0,
    M.MAVLINK_MSG_ID_ALTITUDE: 10.0, M.MAVLINK_MSG_ID_SYS_STATUS: 5.0, M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 5.0,
    M.MAVLINK_MSG_ID_HOME_POSITION: 0.5, M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: 10.0,
    M.MAVLINK_MSG_ID_TIMESYNC: 10.0, M.MAVLINK_MSG_ID_SYSTEM_TIME: 1.0, M.MAVLINK_MSG_ID_PING: 1.0,
    M.MAVLINK_MSG_ID_BATTERY_STATUS: 0.5, M.MAVLINK_MSG_ID_VFR_HUD: 10.0, M.MAVLINK_MSG_ID_GPS_RAW_INT: 10.0,
    M.MAVLINK_MSG_ID_HIGHRES_IMU: 50.0, M.MAVLINK_MSG_ID_ODOMETRY: 30.0, M.MAVLINK_MSG_ID_ATTITUDE_TARGET: 10.0,
}
"""PX4's onboard-mode defaults (PROTOCOL.md 2.2). A PX4 1.14 SIH companion's link carried HIGHRES_IMU,
ODOMETRY and ATTITUDE_TARGET at these rates until it turned them off: the stub streams them too, so a
companion that forgets to pays for them here as on PX4."""
NORMAL_RATES_HZ: dict[int, float] = {
    M.MAVLINK_MSG_ID_HEARTBEAT: 1.0, M.MAVLINK_MSG_ID_ATTITUDE: 15.0, M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 10.0,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 1.0, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 5.0,
    M.MAVLINK_MSG_ID_ALTITUDE: 1.0, M.MAVLINK_MSG_ID_SYS_STATUS: 1.0, M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
    M.MAVLINK_MSG_ID_HOME_POSITION: 0.5, M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: 1.5,
    M.MAVLINK_MSG_ID_SYSTEM_TIME: 1.0, M.MAVLINK_MSG_ID_PING: 0.1, M.MAVLINK_MSG_ID_BATTERY_STATUS: 0.5,
    M.MAVLINK_MSG_ID_VFR_HUD: 4.0, M.MAVLINK_MSG_ID_GPS_RAW_INT: 5.0,
}
AUTOPILOT_VERSION_ID = M.MAVLINK_MSG_ID_AUTOPILOT_VERSION
HEARTBEAT_ID = M.MAVLINK_MSG_ID_HEARTBEAT
STREAMABLE = frozenset(ONBOARD_RATES_HZ) | frozenset(NORMAL_RATES_HZ)
"""Messages a client may ask for with SET_MESSAGE_INTERVAL / REQUEST_MESSAGE (+AUTOPILOT_VERSION)."""


class StreamScheduler:
    """Which streams of one link fall due at sim time t (integer microseconds)."""

    def __init__(self, rates_hz: dict[int, float], phase_seed: int = 0) -> None:
        """phase_seed != 0 staggers the default streams of different vehicles (realtime mode),
        so N vehicles do not all pack their 100 Hz ATTITUDE in the same physics tick."""
        self.default_us = {mid: int(round(1e6 / hz)) for mid, hz in rates_hz.items()}
        self.interval_us: dict[int, int] = dict(self.default_us)
        self.phase_us: dict[int, int] = {mid: (phase_seed * 1237) % iv for mid, iv in self.default_us.items()}
        self.next_due_us: dict[int, int] = dict(self.phase_us)
        self.next_any_us = min(self.next_due_us.values(), default=0)

    def set_interval(self, msg_id: int, interval_us: int, t_us: int) -> None:
        """-1 disables, 0 restores the default (or disables if there is none)."""
        if interval_us == 0:
            interval_us = self.default_us.get(msg_id, -1)
        if interval_us < 0:
            self.interval_us.pop(msg_id, None)
            self.next_due_us.pop(msg_id, None)
        else:
            interval_us = max(interval_us, 1)
            self.interval_us[msg_id] = interval_us
            self.phase_us[msg_id] = 0  # a requested interval sits on the exact grid k * interval
            self.next_due_us[msg_id] = (t_us // interval_us + 1) * interval_us
        self.next_any_us = min(self.next_due_us.values(), default=2**62)

    def get_interval(self, msg_id: int) -> int:
        return self.interval_us.get(msg_id, -1)

    def due(self, t_us: int) -> list[int]:
        if t_us < self.next_any_us:
            return []
        out = []
        nxt = self.next_due_us
        for mid, when in nxt.items():
            if when <= t_us:
                out.append(mid)
                iv, ph = self.interval_us[mid], self.phase_us[mid]
                nxt[mid] = ph + ((t_us - ph) // iv + 1) * iv
        self.next_any_us = min(nxt.values(), default=2**62)
        return out


class Snapshot:
    """Python-list views of the fleet arrays, computed once per emission and only if used."""

    def __init__(self, dyn: FleetDynamics) -> None:
        self._dyn = dyn
        self.pos = dyn.pos_m.tolist()
        self.vel = dyn.vel_m_s.tolist()
        self.yaw = dyn.yaw_rad.tolist()
        self.yaw_rate = dyn.yaw_rate_rad_s.tolist()
        self._att: tuple[list[float], list[float]] | None = None

    def roll_pitch(self) -> tuple[list[float], list[float]]:
        if self._att is None:
            roll, pitch = self._dyn.attitude()
            self._att = (roll.tolist(), pitch.tolist())
        return self._att


@dataclass
class VehicleInfo:
    """What telemetry needs beyond the physics: the autopilot and where the origin is."""

    ap: Autopilot
    lat0_deg: float
    lon0_deg: float
    alt0_m: float
    boot_unix_us: int

    def latlon_e7(self, n_m: float, e_m: float) -> tuple[int, int]:
        lat = self.lat0_deg + math.degrees(n_m / EARTH_RADIUS_M)
        lon = self.lon0_deg + math.degrees(e_m / (EARTH_RADIUS_M * math.cos(math.radians(self.lat0_deg))))
        return int(round(lat * 1e7)), int(round(lon * 1e7))


def _sensor_bits(ap: Autopilot) -> tuple[int, int, int]:
    s = M
    base = (s.MAV_SYS_STATUS_SENSOR_3D_GYRO | s.MAV_SYS_STATUS_SENSOR_3D_ACCEL | s.MAV_SYS_STATUS_SENSOR_3D_MAG
            | s.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE | s.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
            | s.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION | s.MAV_SYS_STATUS_SENSOR_YAW_POSITION
            | s.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL | s.MAV_SYS_STATUS_AHRS | s.MAV_SYS_STATUS_SENSOR_BATTERY)
    position = s.MAV_SYS_STATUS_SENSOR_GPS | s.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
    motors = s.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    prearm = s.MAV_SYS_STATUS_PREARM_CHECK
    present = base | position | motors | prearm
    enabled = base | position | prearm | (motors if ap.armed else 0)
    # GEOFENCE healthy but not present: no fence, and MAVProxy does not report a "fence breach".
    health = base | motors | s.MAV_SYS_STATUS_GEOFENCE | (position if ap.ekf_ready else 0) \
        | (prearm if ap.prearm_ready else 0)
    return present, enabled, health


def _q_from_euler(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy)


def _nan_to_mask(dyn: FleetDynamics, i: int) -> tuple[int, list[float]]:
    fields = np.concatenate([dyn.pos_sp[i], dyn.vel_sp[i], dyn.acc_sp[i]]).tolist()
    mask = 0
    for bit, value in enumerate(fields):
        if value != value:
            mask |= 1 << bit
    if dyn.yaw_sp[i] != dyn.yaw_sp[i]:
        mask |= 1 << 10
    if dyn.yaw_rate_sp[i] != dyn.yaw_rate_sp[i]:
        mask |= 1 << 11
    return mask, [0.0 if v != v else v for v in fields]


def autopilot_version(ap: Autopilot) -> Any:
    caps = (M.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | M.MAV_PROTOCOL_CAPABILITY_MISSION_INT
            | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED)
    if ap.profile.bytewise_params:
        caps |= M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
        version = (1 << 24) | (15 << 16) | (0 << 8) | 255
    else:
        caps |= M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
        version = (4 << 24) | (5 << 16) | (0 << 8) | 255
    return M.MAVLink_autopilot_version_message(caps, version, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8,
                                               0x26AC, 0x0011, 1000 + ap.sysid, [0] * 18)


def build(msg_id: int, v: VehicleInfo, snap: Snapshot, t_us: int) -> Any:
    """One telemetry message for vehicle `v` at sim time t_us, or None if not buildable."""
    builder = _BUILDERS.get(msg_id)
    return None if builder is None else builder(v, snap, t_us)


def _i(v: VehicleInfo) -> int:
    return v.ap.index


def _local(v: VehicleInfo, s: Snapshot, t: int) -> Any:
    p, u = s.pos[_i(v)], s.vel[_i(v)]
    return M.MAVLink_local_position_ned_message(t // 1000, p[0], p[1], p[2], u[0], u[1], u[2])


def _global(v: VehicleInfo, s: Snapshot, t: int) -> Any:
    i = _i(v)
    p, u = s.pos[i], s.vel[i]
    lat, lon = v.latlon_e7(p[0], p[1])
    hdg = int(round(math.degrees(s.yaw[i]) % 360.0 * 100)) % 36000
    return M.MAVLink_global_position_int_message(
        t // 1000, lat, lon, int(round((v.alt0_m - p[2]) * 1000)), int(round(-p[2] * 1000)),
        int(round(u[0] * 100)), int(round(u[1] * 100)), int(round(u[2] * 100)), hdg)


def _attitude(v: VehicleInfo, s: Snapshot, t: int) -> Any:
    i = _i(v)
    roll, pitch = s.roll_pitch()
    return M.MAVLink_attitude_message(t // 1000, roll[i], pitch[i], s.yaw[i], 0.0, 0.0, s.yaw_rate[i])


def _attitude_q(v: VehicleInfo, s: Snapshot, t: int) -> Any:
    i = _i(v)
    roll, pitch = s.roll_pitch()
    q = _q_from_euler(roll[i], pitch[i], s.yaw[i])
    return M.MAVLink_attitude_quaternion_message(t // 1000, *q, 0.0, 0.0, s.yaw_rate[i], [0.0] * 4)


def _altitude(v: VehicleInfo, s: Snapshot, t: int) -> Any:
    d = s.pos[_i(v)][2]
    amsl = v.alt0_m - d
    return M.MAVLink_altitude_message(t, amsl, amsl, -d, -d, math.nan, -d)


def _sys_status(v: VehicleInfo, s: Snapshot, t: int) -> Any:
    present, enabled, health = _sensor_bits(v.ap)
    load = 250 + 10 * (v.ap.index % 5)
    return M.MAVLink_sys_status_message(present, enabled, health, load, 16400, -1, 100, 0, 0, 0, 0, 0, 0, 0, 0, 0)


def _ext_state(v: VehicleInfo, s: Snapshot, t: int) -> Any:
    return M.MAVLink_extended_sys_state_message(M.MAV_VTOL_STATE_UNDEFINED, v.ap.landed_state())


def _home(v: VehicleInfo, s: Snapshot, t: int) -> Any:
    lat, lon = v.latlon_e7(0.0, 0.0)
    return M.MAVLink_home_position_message(lat, lon, int(round(v.alt0_m * 1000)), 0.0, 0.0, 0.0,
                                           [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, t)


def _battery(v: VehicleInfo, s: Snapshot, t: int) -> Any:
    return M.MAVLink_battery_status_message(0, M.MAV_BATTERY_FUNCTION_ALL, M.MAV_BATTERY_TYPE_LIPO, 32767,
                                            [4100] * 4 + [65535] * 6, -1, -1, -1, 100, 0,
                                            M.MAV_BATTERY_CHARGE_STATE_OK, [0] * 4, 0, 0)


def _target(v: VehicleInfo, s: Snapshot, t: int) -> Any:
    dyn = v.ap.dyn
    i = _i(v)
    mask, f = _nan_to_mask(dyn, i)
    yaw = float(dyn.yaw_sp[i]) if mask & (1 << 10) == 0 else 0.0
    rate = float(dyn.yaw_rate_sp[i]) if mask & (1 << 11) == 0 else 0.0
    return M.MAVLink_position_target_local_ned_message(t // 1000, M.MAV_FRAME_LOCAL_NED, mask, *f, yaw, rate)


def _vfr(v: VehicleInfo, s: Snapshot, t: int) -> Any:
    i = _i(v)
    p, u = s.pos[i], s.vel[i]
    speed = math.hypot(u[0], u[1])
    heading = int(math.degrees(s.yaw[i]) % 360.0)
    return M.MAVLink_vfr_hud_message(speed, speed, heading, 50 if v.ap.armed else 0, v.alt0_m - p[2], -u[2])


def _gps(v: VehicleInfo, s: Snapshot, t: int) -> Any:
    i = _i(v)
    p, u = s.pos[i], s.vel[i]
    lat, lon = v.latlon_e7(p[0], p[1])
    fix = M.GPS_FIX_TYPE_3D_FIX if v.ap.ekf_ready else M.GPS_FIX_TYPE_NO_FIX
    cog = int(round(math.degrees(math.atan2(u[1], u[0])) % 360.0 * 100)) % 36000
    alt_mm = int(round((v.alt0_m - p[2]) * 1000))
    return M.MAVLink_gps_raw_int_message(t, fix, lat, lon, alt_mm, 90, 130, int(math.hypot(u[0], u[1]) * 100),
                                         cog, 12, alt_mm, 500, 800, 200, 0, 0)


GRAVITY_M_S2 = 9.80665


def _highres_imu(v: VehicleInfo, s: Snapshot, t: int) -> Any:
    """A level, still IMU (the stub has no accelerometer model): gravity on -z, the yaw rate, a
    fixed field; pressure by the standard atmosphere's 12 Pa a metre near sea level."""
    i = _i(v)
    alt = v.alt0_m - s.pos[i][2]
    return M.MAVLink_highres_imu_message(t, 0.0, 0.0, -GRAVITY_M_S2, 0.0, 0.0, s.yaw_rate[i], 0.21, 0.0, 0.43,
                                         1013.25 - 0.12 * alt, 0.0, alt, 25.0, 0x1FFF)


def _odometry(v: VehicleInfo, s: Snapshot, t: int) -> Any:
    """PX4's form: pose in LOCAL_NED, velocity in the body's FRD frame, covariances unknown (NaN)."""
    i = _i(v)
    p, u, yaw = s.pos[i], s.vel[i], s.yaw[i]
    roll, pitch = s.roll_pitch()
    c, sn = math.cos(yaw), math.sin(yaw)
    return M.MAVLink_odometry_message(t, M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_BODY_FRD, p[0], p[1], p[2],
                                      _q_from_euler(roll[i], pitch[i], yaw), c * u[0] + sn * u[1], -sn * u[0] + c * u[1],
                                      u[2], 0.0, 0.0, s.yaw_rate[i], [math.nan] * 21, [math.nan] * 21, 0,
                                      M.MAV_ESTIMATOR_TYPE_AUTOPILOT, 100)


def _attitude_target(v: VehicleInfo, s: Snapshot, t: int) -> Any:
    """The attitude the position controller asks for: here the one flown (the stub has no attitude loop)."""
    i = _i(v)
    roll, pitch = s.roll_pitch()
    return M.MAVLink_attitude_target_message(t // 1000, 0, _q_from_euler(roll[i], pitch[i], s.yaw[i]), 0.0, 0.0,
                                             s.yaw_rate[i], 0.5 if v.ap.armed else 0.0)


def _system_time(v: VehicleInfo, s: Snapshot, t: int) -> Any:
    return M.MAVLink_system_time_message(v.boot_unix_us + t, t // 1000)


def _timesync(v: VehicleInfo, s: Snapshot, t: int) -> Any:
    return M.MAVLink_timesync_message(0, t * 1000)


def _ping(v: VehicleInfo, s: Snapshot, t: int) -> Any:
    return M.MAVLink_ping_message(t, (t // 1_000_000) & 0xFFFFFFFF, 0, 0)


def _heartbeat(v: VehicleInfo, s: Snapshot, t: int) -> Any:
    return v.ap.heartbeat()


def _version(v: VehicleInfo, s: Snapshot, t: int) -> Any:
    return autopilot_version(v.ap)


_BUILDERS: dict[int, Callable[[VehicleInfo, Snapshot, int], Any]] = {
    M.MAVLINK_MSG_ID_HEARTBEAT: _heartbeat, M.MAVLINK_MSG_ID_SYS_STATUS: _sys_status,
    M.MAVLINK_MSG_ID_SYSTEM_TIME: _system_time, M.MAVLINK_MSG_ID_PING: _ping, M.MAVLINK_MSG_ID_GPS_RAW_INT: _gps,
    M.MAVLINK_MSG_ID_ATTITUDE: _attitude, M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: _attitude_q,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: _local, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: _global,
    M.MAVLINK_MSG_ID_VFR_HUD: _vfr, M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: _target,
    M.MAVLINK_MSG_ID_TIMESYNC: _timesync, M.MAVLINK_MSG_ID_ALTITUDE: _altitude,
    M.MAVLINK_MSG_ID_BATTERY_STATUS: _battery, M.MAVLINK_MSG_ID_HOME_POSITION: _home,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: _ext_state, AUTOPILOT_VERSION_ID: _version,
    M.MAVLINK_MSG_ID_HIGHRES_IMU: _highres_imu, M.MAVLINK_MSG_ID_ODOMETRY: _odometry,
    M.MAVLINK_MSG_ID_ATTITUDE_TARGET: _attitude_target,
}
