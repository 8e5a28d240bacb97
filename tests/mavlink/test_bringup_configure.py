"""CONFIGURE over a lossy link, on a fake clock: its timeout is on progress, its parameter
requests go at once. (A fresh-clone CI run failed one companion's bring-up, "CONFIGURE failed:
timed out after 10 s", over a relay that drops 10 % each way: twenty round trips one after the
other and two unanswered parameter reads took 5-9.5 s of a 10 s limit on the whole phase.)

The vehicle here is a few lines of Python behind the real :class:`Transactions` (retries and
timeouts as in flight); a seeded link drops and delays each message either way."""

from __future__ import annotations

import random
from dataclasses import dataclass, field
from types import SimpleNamespace

import pytest
from pymavlink.dialects.v20 import common as mav

from mass_fleet.mavlink.autopilots import ArduCopter, AutopilotQuirks, Px4, px4_custom_mode
from mass_fleet.mavlink.bringup import BringUp, BringUpConfig, Phase, Target
from mass_fleet.mavlink.errors import PhaseFailed
from mass_fleet.mavlink.messages import CommandSpec, MessageSpec
from mass_fleet.mavlink.transactions import CommandAck, PendingCommand, PendingParam, Transactions

STEP_S = 0.05  # the companion steps its machine at 20 Hz


@dataclass
class Clock:
    now: float = 0.0

    def __call__(self) -> float:
        return self.now


@dataclass
class LossyVehicle:
    """Answers COMMAND_LONG with an ACK and PARAM_* with PARAM_VALUE, across a link that drops
    ``loss`` of the messages each way and delays the rest by up to ``delay_s``."""

    clock: Clock
    quirks: AutopilotQuirks
    loss: float = 0.0
    delay_s: float = 0.0
    params: dict[str, float] = field(default_factory=dict)
    deny_ids: frozenset[int] = frozenset()
    mute_ids: frozenset[int] = frozenset()
    """Message ids whose SET_MESSAGE_INTERVAL the vehicle never answers."""
    seed: int = 1
    sysid: int = 1
    connected: bool = True
    connect_error: None = None
    last_warning: str = ""
    last_statustext: str = ""
    prearm_ok: None = None

    def __post_init__(self) -> None:
        self.heartbeat = SimpleNamespace(custom_mode=px4_custom_mode(4, 3), armed=False)
        self.tx = Transactions()
        self.rng = random.Random(self.seed)
        self.in_flight: list[tuple[float, str, MessageSpec | tuple]] = []
        self.received: list[MessageSpec] = []

    # the VehicleClient calls the bring-up makes
    def start_command(self, spec: CommandSpec) -> PendingCommand:
        pending, first = self.tx.start_command(spec, self.sysid, 1, self.clock())
        self._carry("up", first)
        return pending

    def start_param_read(self, name: str) -> PendingParam:
        pending, first = self.tx.start_param_read(self.sysid, name, self.clock())
        self._carry("up", first)
        return pending

    def start_param_set(self, name: str, value: float, param_type: int) -> PendingParam:
        pending, first = self.tx.start_param_set(self.sysid, name, value, value, param_type, self.clock())
        self._carry("up", first)
        return pending

    def send(self, spec: MessageSpec) -> None:
        self._carry("up", spec)

    def check_alive(self) -> None:
        pass

    def text_since(self, t_s: float, skip: int = 0) -> None:
        return None

    def poll(self) -> int:
        now = self.clock()
        for resend in self.tx.step(now):
            self._carry("up", resend)
        arrived = [m for m in self.in_flight if m[0] <= now]
        self.in_flight = [m for m in self.in_flight if m[0] > now]
        for _, way, msg in sorted(arrived, key=lambda m: m[0]):
            if way == "up":
                self._answer(msg)  # type: ignore[arg-type]
            elif msg[0] == "ack":
                self.tx.on_ack(msg[1], now)
            else:
                self.tx.on_param_value(msg[1], msg[2])
        return len(arrived)

    def _carry(self, way: str, msg: MessageSpec | tuple) -> None:
        if self.rng.random() >= self.loss:
            self.in_flight.append((self.clock() + self.rng.uniform(0.0, self.delay_s), way, msg))

    def _answer(self, msg: MessageSpec) -> None:
        self.received.append(msg)
        f = msg.fields
        if msg.name == "COMMAND_LONG":
            msg_id = int(f["param1"])
            if msg_id in self.mute_ids:
                return
            result = mav.MAV_RESULT_DENIED if msg_id in self.deny_ids else mav.MAV_RESULT_ACCEPTED
            self._carry("down", ("ack", CommandAck(f["command"], result, 0, 0)))
        elif msg.name in ("PARAM_SET", "PARAM_REQUEST_READ"):
            name = f["param_id"].decode()
            if msg.name == "PARAM_SET":
                self.params[name] = f["param_value"]
            if name in self.params:
                self._carry("down", ("param", name, self.params[name]))


NICETIES = tuple((m, -1.0) for m in (mav.MAVLINK_MSG_ID_ATTITUDE, mav.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,
                                     mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, mav.MAVLINK_MSG_ID_ALTITUDE,
                                     mav.MAVLINK_MSG_ID_TIMESYNC, mav.MAVLINK_MSG_ID_VFR_HUD,
                                     mav.MAVLINK_MSG_ID_GPS_RAW_INT, mav.MAVLINK_MSG_ID_HIGHRES_IMU,
                                     mav.MAVLINK_MSG_ID_ODOMETRY, mav.MAVLINK_MSG_ID_ATTITUDE_TARGET,
                                     mav.MAVLINK_MSG_ID_DISTANCE_SENSOR, mav.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW,
                                     mav.MAVLINK_MSG_ID_RC_CHANNELS, mav.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED))
COMPANION_LIKE = BringUpConfig(position_rate_hz=50.0, autopilot_intervals_hz=(("px4", NICETIES),),
                               read_params=(("px4", ("SIH_KDV", "SIH_MASS")),), xy_vel_max_m_s=5.0,
                               acc_hor_max_m_s2=3.0)
"""What a companion asks of a PX4 that flies the reference form: 18 stream requests, two
parameter reads (of parameters a real airframe does not have) and two parameter sets."""


def configure(vehicle: LossyVehicle, config: BringUpConfig, limit_s: float = 120.0) -> tuple[BringUp, float]:
    """Step a bring-up at 20 Hz until it leaves CONFIGURE; the machine and the time CONFIGURE took."""
    machine = BringUp(vehicle, Target(4.0), config)  # type: ignore[arg-type]
    clock = vehicle.clock
    began = None
    while clock.now < limit_s:
        machine.step(clock.now)
        if machine.phase is Phase.CONFIGURE and began is None:
            began = clock.now
        if machine.phase is not Phase.CONFIGURE and began is not None:
            return machine, clock.now - began
        clock.now = round(clock.now + STEP_S, 6)
    raise AssertionError(f"still in {machine.phase} after {limit_s} s")


def test_that_configure_over_a_lossy_radio_finishes_however_long_its_requests_take_together() -> None:
    # given PX4s behind a link that drops 25 % each way and delays up to 50 ms, and the companion's
    # whole list of requests (on the old whole-phase limit of 10 s these took 8-20 s)
    took = []
    for seed in range(20):
        vehicle = LossyVehicle(Clock(), Px4(), loss=0.25, delay_s=0.05, seed=seed)
        # when each configures
        machine, took_s = configure(vehicle, COMPANION_LIKE)
        # then every one gets to PREFLIGHT, with the speed limits set and the missing parameters read as None
        assert machine.phase is Phase.PREFLIGHT, (seed, machine.error)
        assert vehicle.params["MPC_XY_VEL_MAX"] == 5.0 and vehicle.params["MPC_ACC_HOR_MAX"] == 3.0
        assert machine.params_read == {"SIH_KDV": None, "SIH_MASS": None}
        took.append(took_s)
    assert max(took) > COMPANION_LIKE.configure_timeout_s, took  # the case the old limit failed


def test_that_configure_reads_and_sets_parameters_at_once_not_one_after_the_other() -> None:
    # given a clean link to a PX4 that has neither SIH parameter (each read goes unanswered: 2 s)
    vehicle = LossyVehicle(Clock(), Px4())
    # when it configures, then the two reads wait out their 2 s together, not 4 s one after the other
    _, took_s = configure(vehicle, COMPANION_LIKE)
    assert 2.0 <= took_s <= 2.5, took_s
    first_sends = [m.name for m in vehicle.received[:8]]
    assert first_sends.count("PARAM_REQUEST_READ") == 2 and first_sends.count("PARAM_SET") == 2, first_sends


def test_that_a_vehicle_that_stops_answering_fails_configure_naming_what_it_left_unanswered() -> None:
    # given a vehicle that never answers the request for SYS_STATUS
    vehicle = LossyVehicle(Clock(), Px4(), mute_ids=frozenset({mav.MAVLINK_MSG_ID_SYS_STATUS}))
    machine = BringUp(vehicle, Target(4.0), COMPANION_LIKE)  # type: ignore[arg-type]
    # when it configures, then CONFIGURE fails once nothing was answered for its timeout, and says what
    with pytest.raises(PhaseFailed) as failed:
        while vehicle.clock.now < 60.0:
            machine.step(vehicle.clock.now)
            vehicle.clock.now = round(vehicle.clock.now + STEP_S, 6)
    assert failed.value.phase is Phase.CONFIGURE
    assert "answered none of its requests for 10 s" in str(failed.value), failed.value
    assert "SYS_STATUS" in str(failed.value), failed.value
    assert 10.0 <= vehicle.clock.now <= 11.0, vehicle.clock.now


def test_that_px4s_default_streams_are_asked_off_of_px4_only() -> None:
    # given the same configuration, one vehicle a PX4 and one an ArduCopter
    asked = {}
    for quirks in (Px4(), ArduCopter()):
        vehicle = LossyVehicle(Clock(), quirks, deny_ids=frozenset(m for m, _ in NICETIES))
        configure(vehicle, COMPANION_LIKE)
        asked[quirks.name] = {int(m.fields["param1"]) for m in vehicle.received if m.name == "COMMAND_LONG"}
    # then the PX4 was asked to stop its streams, the ArduCopter (which streams only what it is asked for) was not
    offs = {m for m, _ in NICETIES}
    assert offs <= asked["px4"]
    assert not offs & asked["ardupilot"], asked["ardupilot"]
    assert mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED in asked["ardupilot"]
