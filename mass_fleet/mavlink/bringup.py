"""Offboard bring-up and shutdown of one vehicle as explicit phase machines.

PX4:       CONNECT -> CONFIGURE -> PREFLIGHT -> STREAM -> OFFBOARD -> ARM -> CLIMB -> GOTO -> READY
ArduPilot: CONNECT -> CONFIGURE -> PREFLIGHT -> OFFBOARD (GUIDED) -> ARM -> TAKEOFF -> GOTO -> READY

CONFIGURE asks for what the companion needs (LOCAL_POSITION_NED, SYS_STATUS, EXTENDED_SYS_STATE,
SYSTEM_TIME: ArduCopter without MAVProxy streams only HEARTBEAT until asked) and falls back to
REQUEST_DATA_STREAM where SET_MESSAGE_INTERVAL is refused; a refused nicety (turning a stream off)
is noted and the bring-up goes on. Its commands go one at a time (a COMMAND_ACK names only the
command, so two SET_MESSAGE_INTERVALs in flight could not be told apart); its parameter reads and
sets, answered by name, all go at once. Its timeout is on progress, not on the whole phase: it
fails when the vehicle has answered nothing for ``configure_timeout_s`` (over a lossy radio, twenty
round trips with retries and two unanswered reads took 5-9.5 s of a 10 s whole-phase limit).
PREFLIGHT waits for the autopilot's own pre-arm checks
(SYS_STATUS ``MAV_SYS_STATUS_PREARM_CHECK`` healthy), asking again while no SYS_STATUS comes:
silence is never health. Real ArduCopter SITL shows the checks passed ~22 s after boot yet answers
an arm FAILED ("Arm: Need Position Estimate") for ~18 s more; PX4 answers TEMPORARILY_REJECTED
for ~8 s. Both are retried every ``retry_period_s``, the vehicle's words printed every
``status_period_s``, within the phase's timeout; ArduPilot's NAV_TAKEOFF follows the accepted arm
at the next step, well inside its 10 s auto-disarm.
Shutdown:  HOLD -> LAND -> DISARMED

Each phase has its own timeout and fails with :class:`PhaseFailed` naming it. The machines are
driven by ``step(now)``, called by an event loop at its own rate (a lockstep conductor passes sim
time); every call polls the client and, while the machine streams, sends exactly one setpoint
(``StepResult.sent_setpoint``). PX4 rule: once setpoints flow they never stop while the vehicle
may be in OFFBOARD; in READY the machine keeps sending zero-velocity setpoints until the caller
takes over. ``bring_up`` / ``shut_down`` are blocking realtime wrappers.
"""

from __future__ import annotations

import enum
import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from mass_fleet.mavlink.autopilots import AutopilotQuirks, ModeKind
from mass_fleet.mavlink.errors import LinkTimeout, MavlinkError, PhaseFailed, VehicleLost, VehicleRejected, result_name
from mass_fleet.mavlink.messages import CommandSpec, request_data_stream, set_message_interval
from mass_fleet.mavlink.transactions import PendingCommand, PendingParam
from mass_fleet.mavlink.vehicle import Clock, LocalPosition, StatusText, VehicleClient

log = logging.getLogger(__name__)
LOCAL_POSITION_NED_ID = mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED
SYS_STATUS_ID = mavlink.MAVLINK_MSG_ID_SYS_STATUS
EXTENDED_SYS_STATE_ID = mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE
SYSTEM_TIME_ID = mavlink.MAVLINK_MSG_ID_SYSTEM_TIME
TEMP_REJECTED = mavlink.MAV_RESULT_TEMPORARILY_REJECTED
GETTING_READY = frozenset({TEMP_REJECTED, mavlink.MAV_RESULT_FAILED})
"""Answers to a mode change or an arm that mean "not yet": PX4 TEMPORARILY_REJECTED while its
estimator converges, ArduCopter FAILED ("Arm: Need Position Estimate") until its EKF uses GPS."""


REASON_WAIT_S = 0.5
"""How long a refusal's note waits for the STATUSTEXT that says why."""


@dataclass(frozen=True)
class _RefusalNote:
    what: str
    then: str
    sent_s: float
    due_s: float


@dataclass(frozen=True)
class _SetupRequest:
    """One CONFIGURE request: a stream the companion needs, a nicety, or a parameter."""

    start: Callable[[], PendingCommand | PendingParam]
    what: str
    kind: str
    """'needed' (refused: fall back to REQUEST_DATA_STREAM), 'nicety' (refused: noted), 'param' (refused:
    fatal), 'read' (unanswered: the vehicle has no such parameter)."""
    msg_id: int | None = None
    rate_hz: float = 0.0


class Phase(enum.Enum):
    CONNECT = "connect"
    CONFIGURE = "configure"
    PREFLIGHT = "preflight"
    STREAM = "stream"
    OFFBOARD = "offboard"
    ARM = "arm"
    TAKEOFF = "takeoff"
    CLIMB = "climb"
    GOTO = "goto"
    READY = "ready"
    HOLD = "hold"
    LAND = "land"
    DISARMED = "disarmed"
    FAILED = "failed"


@dataclass(frozen=True)
class Target:
    """Where READY is: altitude above the take-off point, and (north, east) in the vehicle's LOCAL_NED."""

    altitude_m: float
    north_m: float = 0.0
    east_m: float = 0.0
    yaw_rad: float | None = None
    """Heading to hold (rad, 0 = north), None = leave the heading alone."""

    @property
    def ned(self) -> tuple[float, float, float]:
        """The READY point in LOCAL_NED (down = minus the altitude)."""
        return (self.north_m, self.east_m, -self.altitude_m)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.altitude_m) and self.altitude_m > 0):
            raise ValueError(f"altitude_m must be > 0, got {self.altitude_m}")


@dataclass(frozen=True)
class BringUpConfig:
    """Rates, limits, controller gains and one timeout per phase (seconds)."""

    position_rate_hz: float | None = 30.0
    """LOCAL_POSITION_NED rate asked with SET_MESSAGE_INTERVAL (e.g. the control rate); None = leave."""
    status_rate_hz: float | None = 2.0
    """SYS_STATUS (pre-arm checks), EXTENDED_SYS_STATE (landed state) and SYSTEM_TIME (the vehicle's
    clock before it has a position) rate asked in CONFIGURE: ArduCopter sends none of them until
    asked; None = leave the autopilot's own rates."""
    extra_intervals_hz: tuple[tuple[int, float], ...] = ()
    """Niceties: more (message id, rate Hz) to set in CONFIGURE, rate -1 turning a stream off. A
    refusal (ArduCopter DENIES ids it has no stream for) is noted and the bring-up goes on."""
    autopilot_intervals_hz: tuple[tuple[str, tuple[tuple[int, float], ...]], ...] = ()
    """(autopilot name, niceties as in ``extra_intervals_hz``) asked of that autopilot only (PX4's
    default onboard streams, which ArduPilot does not send and need not be asked to stop)."""
    read_params: tuple[tuple[str, tuple[str, ...]], ...] = ()
    """(autopilot name, parameter names) to read in CONFIGURE (``BringUp.params_read``); one the
    vehicle does not have is noted and read as None."""
    xy_vel_max_m_s: float | None = None
    """Optional speed cap via PARAM_SET (PX4 MPC_XY_VEL_MAX, ArduPilot WPNAV_SPEED)."""
    acc_hor_max_m_s2: float | None = None
    """Optional accel cap via PARAM_SET (PX4 MPC_ACC_HOR_MAX, ArduPilot WPNAV_ACCEL)."""
    stream_s: float = 1.0
    """PX4: stream zero-velocity setpoints this long before asking for OFFBOARD ..."""
    min_stream_rate_hz: float = 10.0
    """... at no less than this rate (counted setpoints / elapsed time)."""
    climb_speed_m_s: float = 1.5
    """PX4's MPC_TKO_SPEED default: the speed its own takeoff climbs at."""
    goto_speed_m_s: float = 2.0
    kp_xy_per_s: float = 1.0
    kp_z_per_s: float = 1.0
    alt_tolerance_m: float = 0.15
    pos_tolerance_m: float = 0.25
    settle_speed_m_s: float = 0.2
    hold_radius_m: float = 1.0
    """GOTO: this close to the start, a position setpoint at the start replaces the velocity
    command, and the autopilot's own position loop puts the vehicle on the point where the law's
    run begins (the simulator starts it exactly there; held at zero velocity, a vehicle stays
    wherever it stopped inside ``pos_tolerance_m``, and drifts)."""
    settle_s: float = 1.0
    """GOTO: READY once within the tolerances for this long, not on the first sample inside them."""
    position_stale_s: float = 0.5
    """LOCAL_POSITION_NED older than this: command zero velocity and wait."""
    vehicle_clock: bool = False
    """The machine is stepped on the vehicle's clock (lockstep): a position's age is then how far
    the vehicle's newest stamp is past it, not the time since it arrived (a different clock)."""
    retry_period_s: float = 1.0
    """Period of retries of a mode change or arm refused while the vehicle gets ready
    (TEMPORARILY_REJECTED, or FAILED: ArduCopter's "Arm: Need Position Estimate")."""
    connect_timeout_s: float = 10.0
    configure_timeout_s: float = 10.0
    """CONFIGURE fails when the vehicle has answered none of its requests for this long."""
    stream_timeout_s: float = 5.0
    offboard_timeout_s: float = 10.0
    wait_for_preflight: bool = True
    """False: go straight to the mode switch and let the autopilot refuse it (PREFLIGHT passes at once)."""
    preflight_timeout_s: float = 90.0
    """How long PREFLIGHT waits for the pre-arm checks (ArduCopter SITL needs ~22 s after boot)."""
    ask_again_s: float = 3.0
    """PREFLIGHT asks for SYS_STATUS again this often while none has come: silence is not health."""
    status_period_s: float = 5.0
    """Period of the status line (with the vehicle's own words) while a phase waits or retries."""
    arm_timeout_s: float = 60.0
    """ArduCopter SITL accepts arming ~18 s after its pre-arm checks pass (the EKF is not yet using GPS)."""
    takeoff_timeout_s: float = 30.0
    climb_timeout_s: float = 30.0
    goto_timeout_s: float = 60.0
    hold_timeout_s: float = 5.0
    land_timeout_s: float = 60.0
    disarm_after_landed_s: float = 5.0
    """Shutdown: send a (non-forced) disarm if still armed this long after the vehicle reports landed."""

    def timeout_s(self, phase: Phase) -> float:
        return {
            Phase.CONNECT: self.connect_timeout_s, Phase.CONFIGURE: self.configure_timeout_s,
            Phase.PREFLIGHT: self.preflight_timeout_s,
            Phase.STREAM: self.stream_timeout_s, Phase.OFFBOARD: self.offboard_timeout_s,
            Phase.ARM: self.arm_timeout_s, Phase.TAKEOFF: self.takeoff_timeout_s,
            Phase.CLIMB: self.climb_timeout_s, Phase.GOTO: self.goto_timeout_s,
            Phase.HOLD: self.hold_timeout_s, Phase.LAND: self.land_timeout_s,
        }.get(phase, math.inf)


@dataclass(frozen=True)
class Status:
    """One operator line: a phase change (``retry`` False) or a retry/warning within a phase."""

    phase: Phase
    text: str
    now: float
    retry: bool = False


@dataclass(frozen=True)
class StepResult:
    phase: Phase
    sent_setpoint: bool
    done: bool


StatusCallback = Callable[[Status], None]


@dataclass
class _ModeRequest:
    """A command that must be ACCEPTED and then *observed* (HEARTBEAT), with TEMP_REJECTED retries."""

    pending: PendingCommand | None = None
    retry_at: float = -math.inf
    accepted: bool = False
    attempts: int = 0
    report_at: float = -math.inf


class _Machine:
    """Shared phase bookkeeping, command/mode handling and the setpoint stream."""

    terminal: tuple[Phase, ...] = ()

    def __init__(self, client: VehicleClient, config: BringUpConfig, on_status: StatusCallback | None,
                 first: Phase) -> None:
        self.client = client
        self.config = config
        self.on_status = on_status
        self.phase = first
        self.history: list[Phase] = [first]
        self.error: PhaseFailed | None = None
        self._entered_s: float | None = None
        self._req = _ModeRequest()
        self._streaming = False
        self._vel_cmd = (0.0, 0.0, 0.0)
        self._pos_cmd: tuple[float, float, float] | None = None
        """A position to hold instead of ``_vel_cmd`` (LOCAL_NED), for this step only."""
        self._yaw: float | None = None
        self._stale_warned = False

    # ------------------------------------------------------------------ helpers
    @property
    def quirks(self) -> AutopilotQuirks:
        assert self.client.quirks is not None
        return self.client.quirks

    def _status(self, text: str, now: float, retry: bool = False) -> None:
        (log.warning if retry else log.info)("[%s] %s", self.phase.name, text)
        if self.on_status is not None:
            self.on_status(Status(self.phase, text, now, retry))

    def _enter(self, phase: Phase, now: float, text: str = "") -> None:
        self.phase = phase
        self.history.append(phase)
        self._entered_s = now
        self._req = _ModeRequest()
        self._stale_warned = False
        self._status(text or f"entering {phase.name}", now)

    def _fail(self, reason: str, result: int | None = None, cause: BaseException | None = None) -> PhaseFailed:
        err = PhaseFailed(self.phase, reason, result)
        err.__cause__ = cause
        return err

    def _elapsed(self, now: float) -> float:
        assert self._entered_s is not None
        return now - self._entered_s

    def _position_age_s(self, pos: LocalPosition, now: float) -> float:
        if self.config.vehicle_clock:
            stamp = self.client.vehicle_time_ms
            return 0.0 if stamp is None else (stamp - pos.time_boot_ms) / 1000.0
        return now - pos.received_s

    def _fresh_position(self, now: float) -> LocalPosition | None:
        pos = self.client.position
        if pos is None or self._position_age_s(pos, now) > self.config.position_stale_s:
            if not self._stale_warned:
                self._stale_warned = True
                self._status("waiting for LOCAL_POSITION_NED", now, retry=True)
            return None
        self._stale_warned = False
        return pos

    def _request(self, spec: CommandSpec, now: float, what: str, observed: Callable[[], bool],
                 retry_on: frozenset[int] = frozenset({TEMP_REJECTED})) -> bool:
        """Drive one must-be-observed request; True once ``observed()``. A result in ``retry_on`` is
        tried again every ``retry_period_s`` (bounded by the phase timeout); any other refusal raises
        PhaseFailed."""
        req = self._req
        if observed():
            return True
        if req.accepted:
            return False  # ACKed: wait for the HEARTBEAT to show it (bounded by the phase timeout)
        p = req.pending
        if p is None:
            if now >= req.retry_at:
                req.attempts += 1
                req.pending = self.client.start_command(spec)
            return False
        if not p.done:
            return False
        req.pending = None
        if p.error is not None:
            if isinstance(p.error, VehicleLost):
                raise p.error
            raise self._fail(f"{what}: {p.error}", cause=p.error)
        assert p.ack is not None
        if p.ack.result == mavlink.MAV_RESULT_ACCEPTED:
            req.accepted = True
            return observed()
        if p.ack.result in retry_on:
            req.retry_at = now + self.config.retry_period_s
            if now >= req.report_at:  # the vehicle's own words every few seconds, not every second
                req.report_at = now + self.config.status_period_s
                answer = self.client.text_since(p.started_s)
                why = (answer.text if answer else "") or self.client.last_warning or "no reason given"
                verdict = "temporarily rejected" if p.ack.result == TEMP_REJECTED else \
                    f"refused ({result_name(p.ack.result)})"
                self._status(f"{what} {verdict} (attempt {req.attempts}, {self._elapsed(now):.0f} s of "
                             f"{self.config.timeout_s(self.phase):g} s): vehicle says: {why}; retrying", now, retry=True)
            return False
        try:
            p.result_or_raise()
        except MavlinkError as err:
            raise self._fail(f"{what}: {err}", p.ack.result, err) from err
        return False

    def _waited_s(self, now: float) -> float:
        """How long the phase has waited, as its timeout counts it: since it began."""
        return self._elapsed(now)

    def _check_timeout(self, now: float) -> None:
        limit = self.config.timeout_s(self.phase)
        if self._waited_s(now) > limit:
            why = f"timed out after {limit:g} s"
            req = self._req
            if self.phase is Phase.CONFIGURE:
                why = f"the vehicle answered none of its requests for {limit:g} s"
                if self._config_waiting_for:
                    why += f" (last sent again: {self._config_waiting_for})"
            elif req.accepted:
                why += " (command ACCEPTED but the HEARTBEAT never showed it)"
            elif self.phase is Phase.PREFLIGHT and self.client.prearm_ok is None:
                why += (" waiting for a first SYS_STATUS (asked for with SET_MESSAGE_INTERVAL"
                        + (" and REQUEST_DATA_STREAM" if self._sys_status_group() is not None else "")
                        + f"); last vehicle text: {(self.client.last_warning or self.client.last_statustext) or 'none'!r}")
            elif req.attempts:
                why += f" after {req.attempts} attempt(s); last vehicle text: {(self.client.last_warning or self.client.last_statustext)!r}"
            elif self.phase is Phase.PREFLIGHT:
                why += f" waiting for the pre-arm checks; last vehicle text: {(self.client.last_warning or self.client.last_statustext) or 'none'!r}"
            raise self._fail(why, TEMP_REJECTED if req.attempts and not req.accepted else None,
                             LinkTimeout(self.phase.name, limit))

    def _sys_status_group(self) -> int | None:
        return self.quirks.data_stream_for(SYS_STATUS_ID) if self.client.quirks is not None else None

    def _send_stream(self) -> bool:
        if not self._streaming or self.client.sysid is None:
            return False
        if self._pos_cmd is not None:
            self.client.send_position(self._pos_cmd, self._yaw)
            return True
        vn, ve, vd = self._vel_cmd
        if vn == 0.0 and ve == 0.0 and vd == 0.0:
            self.client.send_hold(self._yaw)
        else:
            self.client.send_velocity(self._vel_cmd, self._yaw)
        return True

    # ------------------------------------------------------------------ the step
    def step(self, now: float) -> StepResult:
        """Advance the machine at time ``now`` (same clock as the client); raises PhaseFailed once."""
        if self.phase is Phase.FAILED:
            assert self.error is not None
            raise self.error
        self.client.poll()
        if self._entered_s is None:
            self._entered_s = now
            self._status(f"entering {self.phase.name}", now)
        if self.phase not in self.terminal:
            try:
                self.client.check_alive()
                self._vel_cmd, self._pos_cmd = (0.0, 0.0, 0.0), None
                self._run_phase(now)
                if self.phase not in self.terminal:
                    self._check_timeout(now)
            except VehicleLost as err:
                self._abort(self._fail(f"vehicle lost: {err}", cause=err), now)
            except PhaseFailed as err:
                self._abort(err, now)
        sent = self._send_stream()
        return StepResult(self.phase, sent, self.phase in self.terminal)

    def _abort(self, err: PhaseFailed, now: float) -> None:
        self.error = err
        self._status(str(err), now, retry=True)
        self.phase = Phase.FAILED
        self.history.append(Phase.FAILED)
        self._streaming = False
        raise err

    def _run_phase(self, now: float) -> None:
        raise NotImplementedError


class BringUp(_Machine):
    """CONNECT .. READY for one vehicle (profile chosen from HEARTBEAT.autopilot)."""

    terminal = (Phase.READY,)

    def __init__(self, client: VehicleClient, target: Target, config: BringUpConfig = BringUpConfig(),
                 on_status: StatusCallback | None = None, join_in_flight: Callable[[], bool] | None = None) -> None:
        """``join_in_flight()`` True (a companion restarted while its fleet flies): READY where the
        vehicle is once at altitude, instead of flying back to ``target``'s start position."""
        super().__init__(client, config, on_status, Phase.CONNECT)
        self.target = target
        self._join_in_flight = join_in_flight
        self._yaw = target.yaw_rad
        self._settled_since: float | None = None
        """GOTO: since when the vehicle has been within the READY tolerances (None: it is not)."""
        self._config_queue: list[_SetupRequest] = []
        """CONFIGURE's commands, sent one at a time."""
        self._config_current: PendingCommand | PendingParam | None = None
        self._config_request: _SetupRequest | None = None
        self._config_params: list[_SetupRequest] = []
        """CONFIGURE's parameter reads and sets, sent all at once on its first step ..."""
        self._config_param_pending: list[tuple[_SetupRequest, PendingCommand | PendingParam]] | None = None
        """... and those still unanswered."""
        self._config_answered_s = 0.0
        """When the vehicle last answered a CONFIGURE request (its timeout runs from here)."""
        self._config_waiting_for = ""
        """The request last sent again for want of an answer (named if the phase times out)."""
        self._notes: list[_RefusalNote] = []
        self.params_read: dict[str, float | None] = {}
        """What ``read_params`` read, by name (None: the vehicle has no such parameter)."""
        self._texts_used: list[StatusText] = []
        self._ask_again_s = 0.0
        self._stream_first_s: float | None = None
        self._stream_count = 0
        self._next_report_s = 0.0

    @property
    def ready(self) -> bool:
        return self.phase is Phase.READY

    def _waited_s(self, now: float) -> float:
        """CONFIGURE waits on progress: since the vehicle's last answer, not since the phase began."""
        if self.phase is Phase.CONFIGURE:
            return now - self._config_answered_s
        return super()._waited_s(now)

    def _run_phase(self, now: float) -> None:
        {Phase.CONNECT: self._connect, Phase.CONFIGURE: self._configure, Phase.PREFLIGHT: self._preflight,
         Phase.STREAM: self._stream,
         Phase.OFFBOARD: self._offboard, Phase.ARM: self._arm, Phase.TAKEOFF: self._takeoff,
         Phase.CLIMB: self._climb, Phase.GOTO: self._goto}[self.phase](now)

    # ------------------------------------------------------------------ phases
    def _connect(self, now: float) -> None:
        c = self.client
        if c.connect_error is not None:
            raise self._fail(str(c.connect_error), cause=c.connect_error)
        if not c.connected:
            return
        hb = c.heartbeat
        assert hb is not None
        self._enter(Phase.CONFIGURE, now, f"connected to sysid {c.sysid} ({self.quirks.name}), "
                                          f"mode {self.quirks.mode_name(hb.custom_mode)}, armed {hb.armed}")
        c, cfg = self.client, self.config
        needed: list[tuple[int, float]] = []
        if cfg.position_rate_hz is not None:
            needed.append((LOCAL_POSITION_NED_ID, cfg.position_rate_hz))
        if cfg.status_rate_hz is not None:
            needed += [(SYS_STATUS_ID, cfg.status_rate_hz), (EXTENDED_SYS_STATE_ID, cfg.status_rate_hz),
                       (SYSTEM_TIME_ID, cfg.status_rate_hz)]
        for msg_id, hz in needed:
            self._config_queue.append(_SetupRequest(
                lambda m=msg_id, r=hz: c.start_command(set_message_interval(m, r)),
                f"{_message_name(msg_id)} at {hz:g} Hz", "needed", msg_id, hz))
        niceties = cfg.extra_intervals_hz + dict(cfg.autopilot_intervals_hz).get(self.quirks.name, ())
        for msg_id, hz in niceties:
            what = f"{_message_name(msg_id)} off" if hz < 0 else f"{_message_name(msg_id)} at {hz:g} Hz"
            self._config_queue.append(_SetupRequest(
                lambda m=msg_id, r=hz: c.start_command(set_message_interval(m, r)), what, "nicety", msg_id, hz))
        for name in dict(cfg.read_params).get(self.quirks.name, ()):
            self._config_params.append(_SetupRequest(lambda n=name: c.start_param_read(n), name, "read"))
        for name, value, ptype in self.quirks.speed_limit_params(cfg.xy_vel_max_m_s, cfg.acc_hor_max_m_s2):
            self._config_params.append(_SetupRequest(
                lambda n=name, v=value, t=ptype: c.start_param_set(n, v, t), f"{name} = {value:g}", "param"))
        self._config_answered_s = now

    def _configure(self, now: float) -> None:
        """Commands one at a time from ``_config_queue``; parameter requests all at once."""
        if self._config_param_pending is None:  # first step: every parameter request goes now
            self._config_param_pending = [(req, req.start()) for req in self._config_params]
        still: list[tuple[_SetupRequest, PendingCommand | PendingParam]] = []
        for req, pending in self._config_param_pending:
            if not pending.done:
                still.append((req, pending))
            elif (again := self._configure_answer(req, pending, now)) is not None:
                still.append((again, again.start()))
        self._config_param_pending = still
        cur, req = self._config_current, self._config_request
        if cur is not None:
            if not cur.done:
                return
            assert req is not None
            again = self._configure_answer(req, cur, now)
            self._config_current = None
            if again is not None:
                self._config_queue.insert(0, again)
        self._flush_notes(now)
        if self._config_queue:
            self._config_request = self._config_queue.pop(0)
            self._config_current = self._config_request.start()
            return
        if self._config_param_pending:
            return
        self._flush_notes(now, all_of_them=True)
        self._enter(Phase.PREFLIGHT, now, "waiting for the vehicle's pre-arm checks (position estimate)")
        self._next_report_s = now + self.config.status_period_s
        self._ask_again_s = now + self.config.ask_again_s

    def _configure_answer(self, req: _SetupRequest, done: PendingCommand | PendingParam, now: float
                          ) -> _SetupRequest | None:
        """Take one finished CONFIGURE request's answer; return it if it must be sent again."""
        try:
            if isinstance(done, PendingCommand):
                done.result_or_raise()
            elif req.kind == "read":
                self.params_read[req.what] = done.value_or_raise()
            else:
                done.value_or_raise()
        except VehicleLost:
            raise
        except LinkTimeout:
            if req.kind == "read":  # a parameter the vehicle does not have goes unanswered
                self.params_read[req.what] = None
                self._status(f"vehicle has no parameter {req.what}", now)
                return None
            # unanswered, not refused: on a lossy link all of MAVSDK's sends can go missing; the
            # same request again (they are idempotent), bounded by the progress timeout
            self._status(f"no answer to {req.what}; sending it again", now, retry=True)
            self._config_waiting_for = req.what
            return req
        except VehicleRejected as err:
            if req.kind == "param":
                raise self._fail(str(err), err.result, err) from err
            assert isinstance(done, PendingCommand)
            self._refused(req, err, done.started_s, now)
        except MavlinkError as err:
            raise self._fail(str(err), getattr(err, "result", None), err) from err
        self._config_answered_s = now
        return None

    def _refused(self, req: _SetupRequest, err: VehicleRejected, sent_s: float, now: float) -> None:
        """A stream request refused: a nicety is noted; a needed stream is asked for the old way.
        The note waits a moment for the vehicle's reason: ArduCopter sends it just after the ACK."""
        group = self.quirks.data_stream_for(req.msg_id) if req.kind == "needed" and req.msg_id is not None else None
        if req.kind == "nicety":
            then = "going on without it"
        elif group is not None:
            self._request_group(group, req.rate_hz)
            then = f"asked for it with REQUEST_DATA_STREAM (stream {group}) instead"
        else:
            then = "no other way to ask for it: the phase that needs it will wait for it"
        self._notes.append(_RefusalNote(f"{req.what} refused ({result_name(err.result)}", then, sent_s,
                                        now + REASON_WAIT_S))

    def _flush_notes(self, now: float, *, all_of_them: bool = False) -> None:
        """Say each refusal once its reason came (texts answer refusals in order) or its wait is over."""
        while self._notes:
            note = self._notes[0]
            earlier = sum(1 for used in self._texts_used if used.received_s >= note.sent_s)
            said = self.client.text_since(note.sent_s, skip=earlier)
            if said is None and not all_of_them and now < note.due_s:
                return
            if said is not None:
                self._texts_used.append(said)
            self._notes.pop(0)
            self._status(f"{note.what}; vehicle says: {said.text if said else 'no reason given'}); {note.then}",
                         now, retry=True)

    def _request_group(self, group: int, rate_hz: float) -> None:
        assert self.client.sysid is not None
        self.client.send(request_data_stream(self.client.sysid, group, max(1, int(math.ceil(rate_hz)))))

    def _preflight(self, now: float) -> None:
        c, cfg = self.client, self.config
        if cfg.wait_for_preflight and c.prearm_ok is None:
            # no SYS_STATUS yet: ask again (a vehicle that reboots forgets its rates); never take silence for health
            if now >= self._ask_again_s:
                self._ask_again_s = now + cfg.ask_again_s
                rate = cfg.status_rate_hz or 2.0
                c.start_command(set_message_interval(SYS_STATUS_ID, rate))
                if (group := self._sys_status_group()) is not None:
                    self._request_group(group, rate)
                self._status(f"no SYS_STATUS from the vehicle yet ({self._elapsed(now):.0f} s of "
                             f"{cfg.preflight_timeout_s:g} s); asking for it again", now, retry=True)
            return
        if cfg.wait_for_preflight and c.prearm_ok is False:
            if now >= self._next_report_s:
                self._next_report_s = now + cfg.status_period_s
                self._status(f"pre-arm checks not passed yet ({self._elapsed(now):.0f} s of {cfg.preflight_timeout_s:g} s); "
                             f"vehicle says: {c.last_warning or c.last_statustext or 'nothing'}", now, retry=True)
            return
        if self.quirks.streams_setpoints_before_mode:
            self._streaming = True
            self._enter(Phase.STREAM, now, f"streaming zero-velocity setpoints for {self.config.stream_s:g} s")
        else:
            self._enter(Phase.OFFBOARD, now, f"switching to {self.quirks.mode_name(self._offboard_mode)}")

    @property
    def _offboard_mode(self) -> int:
        return self.quirks.mode_number(ModeKind.OFFBOARD)

    def _stream(self, now: float) -> None:
        # The setpoint of this step is sent after the phase logic; count it now.
        if self._stream_first_s is None:
            self._stream_first_s = now
        self._stream_count += 1
        elapsed = now - self._stream_first_s
        cfg = self.config
        if elapsed >= cfg.stream_s and self._stream_count >= cfg.min_stream_rate_hz * cfg.stream_s:
            self._enter(Phase.OFFBOARD, now, f"{self._stream_count} setpoints in {elapsed:.2f} s; "
                                              f"switching to {self.quirks.mode_name(self._offboard_mode)}")
        elif elapsed > cfg.stream_s and self._stream_count < cfg.min_stream_rate_hz * elapsed * 0.5:
            raise self._fail(f"step() called too slowly: {self._stream_count} setpoints in {elapsed:.2f} s "
                             f"(need >= {cfg.min_stream_rate_hz:g} Hz)")

    def _offboard(self, now: float) -> None:
        hb = self.client.heartbeat
        assert hb is not None
        spec = self.quirks.set_mode(ModeKind.OFFBOARD, hb.armed)
        name = self.quirks.mode_name(self._offboard_mode)
        if self._request(spec, now, name, lambda: self._in_mode(ModeKind.OFFBOARD), GETTING_READY):
            self._enter(Phase.ARM, now, f"HEARTBEAT shows {name}; arming")

    def _in_mode(self, kind: ModeKind) -> bool:
        hb = self.client.heartbeat
        return hb is not None and self.quirks.is_mode(hb.custom_mode, kind)

    def _armed(self) -> bool:
        hb = self.client.heartbeat
        return hb is not None and hb.armed

    def _arm(self, now: float) -> None:
        self._require_mode(ModeKind.OFFBOARD)
        if not self._request(self.quirks.arm(), now, "arming", self._armed, GETTING_READY):
            return
        if self.quirks.needs_takeoff_before_velocity:
            self._enter(Phase.TAKEOFF, now, f"armed; NAV_TAKEOFF to {self.target.altitude_m:g} m at once")
        else:
            self._enter(Phase.CLIMB, now, f"armed; climbing to {self.target.altitude_m:g} m by velocity")

    def _require_mode(self, kind: ModeKind) -> None:
        hb = self.client.heartbeat
        if hb is not None and not self.quirks.is_mode(hb.custom_mode, kind):
            raise self._fail(f"vehicle left {self.quirks.mode_name(self.quirks.mode_number(kind))}: "
                             f"now {self.quirks.mode_name(hb.custom_mode)} "
                             f"({self.client.last_statustext or 'no text'})")

    def _require_armed(self) -> None:
        if not self._armed():
            raise self._fail(f"vehicle disarmed ({self.client.last_statustext or 'no text'})")

    def _takeoff(self, now: float) -> None:
        self._require_armed()
        alt = self.target.altitude_m

        def reached() -> bool:
            pos = self.client.position
            return pos is not None and -pos.down_m >= alt - self.config.alt_tolerance_m

        if self._request(self.quirks.takeoff(alt), now, "takeoff", reached):
            self._streaming = True
            self._enter(Phase.GOTO, now, f"at {alt:g} m; going to N {self.target.north_m:g} "
                                         f"E {self.target.east_m:g}")

    def _z_cmd(self, pos: LocalPosition) -> float:
        err = -self.target.altitude_m - pos.down_m
        return _clamp(self.config.kp_z_per_s * err, self.config.climb_speed_m_s)

    def _climb(self, now: float) -> None:
        self._require_mode(ModeKind.OFFBOARD)
        self._require_armed()
        pos = self._fresh_position(now)
        if pos is None:
            return
        self._vel_cmd = (0.0, 0.0, self._z_cmd(pos))
        cfg = self.config
        if abs(pos.down_m + self.target.altitude_m) < cfg.alt_tolerance_m and abs(pos.vd_m_s) < cfg.settle_speed_m_s:
            self._vel_cmd = (0.0, 0.0, 0.0)
            self._enter(Phase.GOTO, now, f"at {-pos.down_m:.2f} m; going to N {self.target.north_m:g} "
                                         f"E {self.target.east_m:g}")

    def _goto(self, now: float) -> None:
        self._require_mode(ModeKind.OFFBOARD)
        self._require_armed()
        pos = self._fresh_position(now)
        if pos is None:
            return
        if self._join_in_flight is not None and self._join_in_flight():
            self._vel_cmd = (0.0, 0.0, self._z_cmd(pos))
            self._enter(Phase.READY, now, f"READY at N {pos.north_m:.2f} E {pos.east_m:.2f} "
                                          f"alt {-pos.down_m:.2f} m; joining the fleet in flight")
            return
        cfg = self.config
        en, ee = self.target.north_m - pos.north_m, self.target.east_m - pos.east_m
        if math.hypot(en, ee) < cfg.hold_radius_m:
            self._pos_cmd = self.target.ned
        else:
            vn, ve = cfg.kp_xy_per_s * en, cfg.kp_xy_per_s * ee
            speed = math.hypot(vn, ve)
            if speed > cfg.goto_speed_m_s:
                vn, ve = vn * cfg.goto_speed_m_s / speed, ve * cfg.goto_speed_m_s / speed
            self._vel_cmd = (vn, ve, self._z_cmd(pos))
        inside = (math.hypot(en, ee) < cfg.pos_tolerance_m and math.hypot(pos.vn_m_s, pos.ve_m_s) < cfg.settle_speed_m_s
                  and abs(pos.down_m + self.target.altitude_m) < cfg.alt_tolerance_m)
        if not inside:
            self._settled_since = None
        elif self._settled_since is None:
            self._settled_since = now
        elif now - self._settled_since >= cfg.settle_s:
            self._enter(Phase.READY, now, f"READY at N {pos.north_m:.2f} E {pos.east_m:.2f} "
                                          f"alt {-pos.down_m:.2f} m; holding")


class Shutdown(_Machine):
    """HOLD -> LAND -> DISARMED. PX4: zero-velocity setpoints continue until the HEARTBEAT leaves OFFBOARD."""

    terminal = (Phase.DISARMED,)

    def __init__(self, client: VehicleClient, config: BringUpConfig = BringUpConfig(),
                 on_status: StatusCallback | None = None, streaming: bool = True) -> None:
        super().__init__(client, config, on_status, Phase.HOLD)
        self._streaming = streaming and client.quirks is not None and self._in(ModeKind.OFFBOARD)
        self._landed_since: float | None = None
        self._disarm: PendingCommand | None = None

    def _in(self, kind: ModeKind) -> bool:
        hb = self.client.heartbeat
        return hb is not None and self.client.quirks is not None and self.client.quirks.is_mode(hb.custom_mode, kind)

    def _armed(self) -> bool:
        hb = self.client.heartbeat
        return hb is not None and hb.armed

    def _run_phase(self, now: float) -> None:
        if self.client.quirks is None:
            raise self._fail("not connected")
        if not self._armed():
            self._streaming = False
            self._enter(Phase.DISARMED, now, "disarmed")
            return
        if self.phase is Phase.HOLD:
            self._hold(now)
        else:
            self._land(now)

    def _hold(self, now: float) -> None:
        spec = self.quirks.set_mode(ModeKind.HOLD, armed=True)
        name = self.quirks.mode_name(self.quirks.mode_number(ModeKind.HOLD))
        try:
            done = self._request(spec, now, name, lambda: self._in(ModeKind.HOLD))
            if not done and self._elapsed(now) > self.config.hold_timeout_s:
                raise self._fail(f"timed out after {self.config.hold_timeout_s:g} s")
        except PhaseFailed as err:  # landing is still the safe thing to do
            self._status(f"{err}; landing anyway", now, retry=True)
            done = True
        if done:
            self._streaming = False
            self._enter(Phase.LAND, now, "landing")

    def _land(self, now: float) -> None:
        landing = self._in(ModeKind.LAND) or self.client.landed_state in (
            mavlink.MAV_LANDED_STATE_LANDING, mavlink.MAV_LANDED_STATE_ON_GROUND)
        if not self._request(self.quirks.land(), now, "land", lambda: landing):
            return
        if self.client.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND:
            if self._landed_since is None:
                self._landed_since = now
                self._status("landed; waiting for disarm", now)
            elif now - self._landed_since > self.config.disarm_after_landed_s and self._disarm is None:
                self._status("still armed on the ground; sending disarm", now, retry=True)
                self._disarm = self.client.start_command(self.quirks.disarm())
        else:
            self._landed_since = None


def _message_name(msg_id: int) -> str:
    entry = mavlink.mavlink_map.get(msg_id)
    return entry.msgname if entry is not None else f"message {msg_id}"


def _clamp(x: float, limit: float) -> float:
    return max(-limit, min(limit, x))


# ---------------------------------------------------------------------- blocking wrappers
def _wall_sleep_until(deadline: float) -> None:
    delay = deadline - time.monotonic()
    if delay > 0:
        time.sleep(delay)


def run_machine(machine: _Machine, clock: Clock = time.monotonic,
                sleep_until: Callable[[float], None] | None = None, rate_hz: float = 20.0) -> _Machine:
    """Step ``machine`` at ``rate_hz`` on absolute deadlines until it reaches its terminal phase."""
    if sleep_until is None:
        if clock is not time.monotonic:
            raise ValueError("pass sleep_until when clock is not time.monotonic")
        sleep_until = _wall_sleep_until
    period = 1.0 / rate_hz
    deadline = clock()
    while True:
        if machine.step(clock()).done:
            return machine
        deadline += period
        now = clock()
        if deadline < now - period:  # fell far behind: do not burst, restart the grid
            deadline = now
        sleep_until(deadline)


def bring_up(client: VehicleClient, target: Target, clock: Clock = time.monotonic,
             sleep_until: Callable[[float], None] | None = None, *, config: BringUpConfig = BringUpConfig(),
             on_status: StatusCallback | None = None, rate_hz: float = 20.0) -> BringUp:
    """Blocking bring-up to READY (raises PhaseFailed). The caller must keep streaming setpoints
    (``machine.step(now)`` in READY sends zero velocity) within PX4's COM_OF_LOSS_T (1 s)."""
    machine = BringUp(client, target, config, on_status)
    run_machine(machine, clock, sleep_until, rate_hz)
    return machine


def shut_down(client: VehicleClient, clock: Clock = time.monotonic,
              sleep_until: Callable[[float], None] | None = None, *, config: BringUpConfig = BringUpConfig(),
              on_status: StatusCallback | None = None, rate_hz: float = 20.0) -> Shutdown:
    """Blocking HOLD -> LAND -> DISARMED (raises PhaseFailed)."""
    machine = Shutdown(client, config, on_status)
    run_machine(machine, clock, sleep_until, rate_hz)
    return machine


__all__ = ["BringUp", "BringUpConfig", "Phase", "Shutdown", "Status", "StepResult", "Target", "bring_up",
           "run_machine", "shut_down"]
