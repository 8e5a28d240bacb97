"""One agent's companion process: bring its vehicle up, fly the law, bring it down.

One thread of our own, one small loop: it waits on the MAVLink socket and on a wake-up pipe that
the bus pokes from its threads (Zenoh callbacks never touch our state), with deadlines for the
control tick. The law is the core's, called with this agent's own reading and its neighbours'
data only.

Lockstep tick k: wait for telemetry stamped with tick k's vehicle time (the release tick's + k Tc:
the world publishes no tick message in between); read the sensors against the truth at t_k, which
the scenario fixes (world/truth.py); publish this tick's state; wait for every live neighbour's
tick-k state; compute u; send ``v + u Tc`` with ``u`` as feed-forward, stamped with the telemetry
time so the conductor knows this tick's setpoint has arrived. Per tick that is one telemetry
datagram and the neighbours' states in, one state and one setpoint out, and two wake-ups of this
thread: the telemetry, and the neighbour state that completes the barrier.
"""

from __future__ import annotations

import json
import logging
import os
import selectors
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Literal

import numpy as np
from pymavlink.dialects.v20 import common as mav

from mass_fleet.agent.bus_phase import BUS_PHASE
from mass_fleet.agent.neighbours import neighbour_data
from mass_fleet.agent.scheduling import enter_fifo, leave_fifo
from mass_fleet.agent.setpoints import FormChoice, ReferenceModel, SetpointForm, choose_form
from mass_fleet.agent.sensor import SimulatedSensors
from mass_fleet.agent.tick_log import TickLog
from mass_fleet.comms.bus import Bus, Clock
from mass_fleet.comms.endpoint_base import Received
from mass_fleet.comms.messages import AgentPhase, AgentState, ClockTick
from mass_fleet.comms.plausibility import PlausibilityLimits
from mass_fleet.config import build
from mass_fleet.config.models import Scenario
from mass_fleet.core.formation import shrink_step
from mass_fleet.core.law import AgentMemory, Perception, agent_tick
from mass_fleet.errors import MassFleetError
from mass_fleet.mavlink.autopilots import ModeKind
from mass_fleet.mavlink.bringup import BringUp, BringUpConfig, Phase, Shutdown, Status, Target
from mass_fleet.mavlink.errors import MavlinkError, VehicleLost
from mass_fleet.mavlink.vehicle import VehicleClient
from mass_fleet.world.conductor import LOCKSTEP_LOSS_TIMEOUT_S
from mass_fleet.world.truth import GroundTruth
from mass_fleet.world.vehicle_clock_limit import wait_limit

log = logging.getLogger("mass_fleet.agent")
ClockMode = Literal["realtime", "lockstep"]
_STEP_S = 0.05  # bring-up / shutdown machine rate (20 Hz)
LOCKSTEP_VEHICLE_SILENCE_S = 2 * LOCKSTEP_LOSS_TIMEOUT_S
"""Lockstep: how long the vehicle may be silent before it counts as lost (realtime: MAVSDK's 3 s).
Its simulator sends only when the world steps it, and the world holds a step up to
LOCKSTEP_LOSS_TIMEOUT_S for one slow companion, and longer on a machine short of CPU: 3 s would take
that pause for a lost vehicle. A vehicle simulator that dies is the world's to report (it steps the
vehicles over its control channel)."""
SIH_DRAG_PARAMS = ("SIH_KDV", "SIH_MASS")
"""PX4 SIH's airframe: drag force KDV * v on a body of MASS (simulator_sih)."""
REFERENCE_TRIM_PER_S = 0.3
"""Reference form: gain of the integral on the tracking error (setpoints.ReferenceModel.trim); its
3 s time constant stays clear of PX4's own position loop (0.95 /s)."""
REFERENCE_LEASH_M = 3.0
"""Reference form: a vehicle this far from the law's reference (held back by its own limits, a
gust, a failsafe) gets the reference put back on it rather than chase it."""
PROPAGATION_LIMIT_PERIODS = 3
"""Realtime: telemetry is propagated to now by at most this many control periods. A sample is
normally under one period old; an older one means the vehicle went quiet (an overloaded vehicle
simulator, a lossy link), and extrapolating its last motion further would be fiction: the
neighbours would see the position jump back when telemetry returns (``implausible_jump``)."""
_UNNEEDED_STREAMS = (mav.MAVLINK_MSG_ID_ATTITUDE, mav.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,
                     mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, mav.MAVLINK_MSG_ID_ALTITUDE, mav.MAVLINK_MSG_ID_TIMESYNC,
                     mav.MAVLINK_MSG_ID_VFR_HUD, mav.MAVLINK_MSG_ID_GPS_RAW_INT,
                     mav.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED,
                     mav.MAVLINK_MSG_ID_HIGHRES_IMU, mav.MAVLINK_MSG_ID_ODOMETRY, mav.MAVLINK_MSG_ID_ATTITUDE_TARGET,
                     mav.MAVLINK_MSG_ID_DISTANCE_SENSOR, mav.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW,
                     mav.MAVLINK_MSG_ID_RC_CHANNELS)
"""PX4 streams these on the onboard link by default; the law needs only
LOCAL_POSITION_NED (asked at the control rate), and parsing the rest cost the companion more than
the law itself. A PX4 1.14 SIH companion's tlog with only the first eight off still carried
HIGHRES_IMU at 50 Hz, ODOMETRY at 30 Hz and DISTANCE_SENSOR, ATTITUDE_TARGET and SERVO_OUTPUT_RAW at
10 Hz each: 110 messages a second, twice the telemetry the law reads. They are asked of PX4 only:
ArduPilot streams only what it is asked for, and would answer each request with a DENIED."""


def propagate(pos: np.ndarray, vel: np.ndarray, u: np.ndarray, age_s: float, limit_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Position and velocity ``age_s`` after a telemetry sample, under the commanded acceleration
    ``u``, for at most ``limit_s`` (PROPAGATION_LIMIT_PERIODS)."""
    age = min(max(0.0, age_s), limit_s)
    return pos + vel * age + 0.5 * u * age * age, vel + u * age


class AgentError(MassFleetError):
    pass


class LockstepTicks:
    """Lockstep tick numbers and the vehicle time that begins each: tick k starts when telemetry
    stamped ``(release_us + (k - k0) period_us) // 1000`` ms (the conductor's stamp) is in."""

    def __init__(self, release_us: int, period_us: int, k0: int = 0) -> None:
        self.release_us = release_us
        self.period_us = period_us
        self.k0 = k0
        self.k = k0

    def stamp_of(self, k: int) -> int:
        return (self.release_us + (k - self.k0) * self.period_us) // 1000

    @property
    def stamp_ms(self) -> int:
        return self.stamp_of(self.k)

    def next(self) -> None:
        self.k += 1

    def catch_up(self, telemetry_ms: int) -> None:
        """Move on to the newest tick the telemetry has reached."""
        while self.stamp_of(self.k + 1) <= telemetry_ms:
            self.k += 1


class _Wakeup:
    """A pipe the bus's threads write to, so the loop's select() returns when data arrives."""

    def __init__(self) -> None:
        self.r, self.w = os.pipe()
        os.set_blocking(self.r, False)
        os.set_blocking(self.w, False)

    def poke(self) -> None:
        try:
            os.write(self.w, b"x")
        except (BlockingIOError, OSError):
            pass

    def drain(self) -> None:
        try:
            while os.read(self.r, 4096):
                pass
        except (BlockingIOError, OSError):
            pass

    def close(self) -> None:
        for fd in (self.r, self.w):
            try:
                os.close(fd)
            except OSError:
                pass


def follow_fd(selector: selectors.BaseSelector, registered: int, fd: int) -> int:
    """Keep ``selector`` reading the vehicle link's current ``fd`` (``registered`` is the one it
    reads now, -1 for none); returns the fd it reads. A ``tcpin`` link moves from its listening
    socket to the vehicle's connection; a dead link (-1) stays as it was."""
    if fd < 0 or fd == registered:
        return registered
    if registered >= 0:
        selector.unregister(registered)
    selector.register(fd, selectors.EVENT_READ)
    return fd


@dataclass
class AgentConfig:
    agent_id: int
    vehicle_url: str
    clock: ClockMode
    spawn_m: tuple[float, float]
    """Where the vehicle's LOCAL_NED origin sits in the fleet frame (its spawn point)."""
    neighbour_timeout_s: float = 10.0
    """Lockstep: how long a tick waits for a live neighbour's state (one whose token is gone is not
    waited for at all). Long on purpose: a slow neighbour taken for a missing one makes the run no
    longer deterministic; 2 s was passed once by a state held up in a flood of hostile payloads."""
    ready_timeout_s: float = 120.0
    start_m: tuple[float, float] | None = None
    """Fleet-frame release point (None: the spawn, where the built-in stubs put each vehicle)."""
    tlog: Path | None = None
    """Keep a .tlog of the vehicle link here (external vehicles; the stubs keep their own)."""
    ticks_log: Path | None = None
    """Record every control tick here (agent/tick_log.py)."""
    preflight_timeout_s: float = 90.0
    """How long the bring-up waits for the autopilot's pre-arm checks (a cold GPS can take longer)."""
    signing_key: bytes | None = None
    """MAVLink 2 signing key for the vehicle link (None: unsigned, as MAVSDK)."""
    signing_timestamp: int = 0
    rt_priority: int = 0
    """SCHED_FIFO priority of the control thread while it flies in realtime (0: normal scheduling)."""
    setpoint_form: str = "auto"
    """``auto`` (by the autopilot: agent/setpoints.py), ``velocity_accel`` or ``reference``."""
    stub_vehicle: bool = False
    """The vehicle is a mass-fleet stub (an ideal double integrator; ``auto`` then flies velocity_accel)."""


class AgentNode:
    """One agent's companion. ``clock`` stamps everything the node times (telemetry, neighbour
    states, ticks, deadlines); ``vehicle`` is a client to fly instead of one opened on
    ``config.vehicle_url`` (tests fly a fake)."""

    def __init__(self, scenario: Scenario, config: AgentConfig, bus: Bus, fleet: str, *,
                 clock: Clock = time.monotonic, vehicle: VehicleClient | None = None) -> None:
        self.clock = clock
        self.s = scenario
        self.cfg = config
        self.i = config.agent_id
        graph = build.scenario_graph(scenario)
        offsets = build.formation_offsets(scenario)
        self.slots = [j + 1 for j in graph.neighbours[self.i - 1]]
        self.offset = offsets[self.i - 1]
        self.slot_offsets = offsets[[j - 1 for j in self.slots]]
        self.params = build.law_params(scenario)
        self.spawn = np.array(config.spawn_m, dtype=float)
        self.altitude = scenario.fleet.altitude_m
        self.sensors = SimulatedSensors(scenario.run.seed, self.i, scenario.fleet.agent_count, scenario.source.sensor_noise,
                                        scenario.source.range_beacon, scenario.fleet.sensing_range_m)
        self.wakeup = _Wakeup()
        leader = None if self.i == 1 or 1 in self.slots else 1
        # the loop sleeps on the wake-up pipe only for ticks and liveliness. In lockstep the
        # neighbour states wait in queues until this thread takes them (comms/endpoints.py), so no
        # Python runs on the bus's threads for them; a realtime companion judges a state's age from
        # its arrival, so it keeps them as they come, on the bus's threads, waking nobody
        # neighbour states no real agent could send are dropped (comms/plausibility.py): faster
        # than the scenario's speed limit, and, in realtime, ahead of the fleet's flight time
        limits = PlausibilityLimits(max_speed_m_s=scenario.fleet.limits.speed_max_m_s,
                                    max_time_lead_s=None if config.clock == "lockstep" else 1.0)
        self.bus = bus.agent_endpoint(fleet, self.i, self.slots, leader_id=leader, clock=clock, on_update=self.wakeup.poke,
                                      hook_on_states=False, truth=False, plausibility=limits,
                                      queued_states=config.clock == "lockstep")
        self.truth = GroundTruth(scenario)
        self.tick_log = TickLog(config.ticks_log, self.slots) if config.ticks_log is not None else None
        self.client = vehicle if vehicle is not None else VehicleClient(
            config.vehicle_url, clock=clock, tlog=config.tlog, signing_key=config.signing_key,
            signing_timestamp=config.signing_timestamp,
            **({"heartbeat_timeout_s": LOCKSTEP_VEHICLE_SILENCE_S} if config.clock == "lockstep" else {}))
        if config.clock == "lockstep":
            self.client.setpoint_stamp_ms = lambda: 0
        self.selector = selectors.DefaultSelector()
        self.selector.register(self.wakeup.r, selectors.EVENT_READ)
        self._mav_fd = -1
        """The vehicle link's fd in ``selector`` (-1: none yet); a ``tcpin`` link's moves once."""
        self.phase = AgentPhase.STARTING
        self._last_status = 0.0
        self.memory = AgentMemory.zeros()
        self.scale = 1.0
        self.shrink_target = 1.0
        self.seq = 0
        self.ticks = 0
        self.degraded_ticks = 0
        self.stale_telemetry_ticks = 0
        """Realtime ticks flown on telemetry older than the propagation limit (each propagated to it)."""
        self._propagation_limit_s = PROPAGATION_LIMIT_PERIODS / scenario.run.control_rate_hz
        self.worst_age_s = 0.0
        """Realtime: the oldest neighbour sample the law used (SCENARIOS.md's tau)."""
        self.missed_ticks = 0
        """Realtime: control deadlines skipped because the loop was late."""
        self.latency_s: list[float] = []
        """Per tick: from taking the telemetry sample to the setpoint leaving (lockstep: including the
        wait for the neighbours' states of the tick)."""
        self.timing = {"inputs": 0.0, "sense_publish": 0.0, "neighbours": 0.0, "law_send": 0.0}
        """Wall seconds spent per part of the run's ticks (logged at the end: where latency goes)."""
        self.cpu = {**dict.fromkeys(self.timing, 0.0), "tick_log": 0.0}
        """This thread's CPU seconds per part of the run's ticks (logged at the end: where a tick's
        cost goes; ``inputs`` is the wait for the tick's telemetry, or in realtime for its deadline)."""
        self.form: FormChoice | None = None
        """The setpoint form, chosen once the autopilot is known (after bring-up)."""
        self.reference = ReferenceModel(scenario.fleet.limits.speed_max_m_s, REFERENCE_LEASH_M, REFERENCE_TRIM_PER_S)
        self._last_u = (0.0, 0.0)
        """The horizontal acceleration of the last setpoint sent: what the vehicle flies until the next."""
        self._last_t_s: float | None = None
        self.drag_per_s = 0.0

    # ------------------------------------------------------------------ plumbing

    def _set_phase(self, phase: AgentPhase, text: str = "") -> None:
        if phase != self.phase or text:
            log.info("agent %d: %s %s", self.i, phase.label, text)
        self.phase = phase
        self.bus.publish_status(int(phase), text[:200])
        self._last_status = self.clock()

    def _wait(self, until: Callable[[], bool], timeout_s: float, what: str) -> None:
        """Serve the MAVLink socket and the bus until ``until()`` holds; raise after ``timeout_s``."""
        deadline = self.clock() + timeout_s
        while True:
            self.client.poll()
            self.client.check_alive()
            if until():
                return
            left = deadline - self.clock()
            if left <= 0:
                raise AgentError(f"agent {self.i}: timed out after {timeout_s:.1f} s waiting for {what}")
            self._select(min(left, 0.1))

    def _select(self, timeout_s: float) -> None:
        self._mav_fd = follow_fd(self.selector, self._mav_fd, self.client.fileno())
        for key, _ in self.selector.select(timeout_s):
            if key.fd == self.wakeup.r:
                self.wakeup.drain()
        self.bus.drain()  # lockstep: the neighbour states that came meanwhile, so that no queue fills

    def _on_status(self, status: Status) -> None:
        self._set_phase(BUS_PHASE[status.phase], status.text if status.retry else "")

    def _run_machine(self, machine: BringUp | Shutdown, done: Callable[[], bool], timeout_s: float) -> None:
        """Step a bring-up/shutdown machine until ``done()``.

        Realtime: at 20 Hz on the wall clock, for ``timeout_s``. Lockstep: once per vehicle step (each
        brings new telemetry), on the vehicle's clock, so the setpoint stream keeps pace with the
        simulated autopilot however fast the conductor runs it (its COM_OF_LOSS_T is in vehicle time
        too); and for as long as ``timeout_s`` would take at the world's pre-release pace, on that
        clock (vehicle_clock_limit.py), so a companion short of CPU is slow, not failed.
        The machine's clock counts from the first telemetry it sees, so vehicle time that passed
        before (the world stepping the vehicles while this companion warmed up) cannot time out the
        phase it is in.
        """
        limit = wait_limit(self.cfg.clock, timeout_s, self.clock())
        next_step = self.clock()
        last: tuple[int | None, int] | None = None
        first_ms: int | None = None
        while not done():
            now = self.clock()
            if self.cfg.clock == "lockstep":
                # the vehicle's clock from any stamped message; before one came (ArduCopter sends only
                # HEARTBEAT until asked), every new message is a step at time 0
                stamp = self.client.vehicle_time_ms
                seen = (stamp, self.client.counters["rx_messages"] if stamp is None else 0)
                if seen != last:
                    first_ms = stamp if first_ms is None else first_ms
                    machine.step(0.0 if stamp is None or first_ms is None else (stamp - first_ms) / 1000.0)
                over = limit.exceeded(now, None if stamp is None else stamp / 1000.0, moved=seen != last)
                last = seen
                self._select(0.05)
                self.client.poll()
            else:
                if now >= next_step:
                    machine.step(now)
                    next_step += _STEP_S
                self._select(max(0.0, min(next_step - self.clock(), 0.05)))
                over = limit.exceeded(now)
            if over:
                raise AgentError(f"agent {self.i}: {machine.phase.name.lower()} did not finish within {over}")

    # ------------------------------------------------------------------ phases

    def bring_up(self) -> None:
        drag_auto = self.s.fleet.vehicles.drag_per_s is None and self.cfg.setpoint_form != "velocity_accel"
        config = BringUpConfig(position_rate_hz=self.s.run.control_rate_hz, preflight_timeout_s=self.cfg.preflight_timeout_s,
                               read_params=((("px4", SIH_DRAG_PARAMS),) if drag_auto and not self.cfg.stub_vehicle else ()),
                               autopilot_intervals_hz=(("px4", tuple((m, -1.0) for m in _UNNEEDED_STREAMS)),),
                               vehicle_clock=self.cfg.clock == "lockstep",
                               xy_vel_max_m_s=self.s.fleet.limits.speed_max_m_s,
                               acc_hor_max_m_s2=self.s.fleet.limits.accel_max_m_s2)
        start = self.spawn if self.cfg.start_m is None else np.array(self.cfg.start_m, dtype=float)
        north, east = (float(x) for x in start - self.spawn)  # the release point in the vehicle's LOCAL_NED
        self.machine = BringUp(self.client, Target(self.altitude, north, east), config, self._on_status,
                               join_in_flight=self._fleet_in_flight)
        self._set_phase(AgentPhase.CONNECT)
        self._run_machine(self.machine, lambda: self.machine.ready, self.cfg.ready_timeout_s)
        assert self.client.quirks is not None
        self.form = choose_form(self.cfg.setpoint_form, self.client.quirks.name, stub=self.cfg.stub_vehicle)
        self.drag_per_s, drag_from = self._drag(self.machine.params_read)
        log.info("agent %d: setpoint form %s", self.i, json.dumps({
            "form": self.form.form.value, "reason": self.form.reason,
            **({"drag_per_s": round(self.drag_per_s, 4), "drag_from": drag_from} if self._flies_reference else {})}))
        self._set_phase(AgentPhase.READY)

    def _fleet_in_flight(self) -> bool:
        """The world released the fleet before we were ready: we are a restarted companion."""
        tick = self.bus.latest_tick()
        joining = tick is not None and tick.released and not tick.finished
        if joining and self.cfg.clock == "lockstep":
            raise AgentError(f"agent {self.i}: the fleet is already flying in lockstep, which cannot wait for a late companion")
        return joining

    def hold_until_release(self) -> ClockTick:
        """READY: keep the vehicle in place (streaming) until the world releases the fleet.

        Realtime: at its start point, by a position setpoint (the bring-up's last one); lockstep: a
        zero-velocity hold stamped per step, and the simulator places it on the start at release."""
        last_answered = None
        limit = wait_limit(self.cfg.clock, self.cfg.ready_timeout_s, self.clock())
        next_hold = self.clock()
        while True:
            self.client.poll()
            self.client.check_alive()
            tick = self.bus.latest_tick()
            if tick is not None and tick.released:
                return tick
            now = self.clock()
            if self.cfg.clock == "lockstep":
                # one hold per vehicle step (each brings new telemetry), stamped just before that
                # step's time: it keeps offboard alive and can never pass for a law setpoint
                p = self.client.position
                stepped = False
                if p is not None and p.time_boot_ms != last_answered:
                    self.client.send_hold(time_boot_ms=p.time_boot_ms - 1)
                    last_answered, stepped = p.time_boot_ms, True
                over = limit.exceeded(now, None if p is None else p.time_boot_ms / 1000.0, moved=stepped)
            else:
                if now >= next_hold:
                    self.client.send_position(self.machine.target.ned, self.machine.target.yaw_rad)
                    next_hold = now + _STEP_S
                over = limit.exceeded(now)
            if now - self._last_status > 1.0:
                self._set_phase(AgentPhase.READY)
            if over:
                raise AgentError(f"agent {self.i}: not released within {over}")
            self._select(0.02)

    def _position(self, now_s: float | None = None) -> tuple[np.ndarray, np.ndarray, float]:
        """Fleet-frame position and velocity from the latest telemetry (realtime: propagated to now
        under the acceleration last commanded).

        The velocity matters as much as the position: the setpoint is ``v + u Tc`` (MODEL.md), so
        a velocity as old as the telemetry sample (up to a period at the control rate) would take
        back the acceleration flown since, every tick, and leave the vehicle a fraction of the
        law's acceleration."""
        p = self.client.position
        assert p is not None
        vel = np.array([p.vn_m_s, p.ve_m_s])
        pos = self.spawn + np.array([p.north_m, p.east_m])
        if now_s is not None:
            age = now_s - p.received_s
            if age > self._propagation_limit_s:  # a silent vehicle: what it did since is unknown
                self.stale_telemetry_ticks += 1
            pos, vel = propagate(pos, vel, np.array(self._last_u), age, self._propagation_limit_s)
        return pos, vel, p.down_m

    def _leader_scale(self, tick: int | None, snapshot: dict[int, Received]) -> float:
        """The formation scale the leader last sent (in lockstep: of this tick), from this tick's
        ``snapshot`` when the leader is a neighbour."""
        if self.i == 1:
            return self.scale
        r = snapshot.get(1) if 1 in self.slots else self.bus.leader()
        if r is not None and (tick is None or r.state.tick == tick):
            self.scale = r.state.scale
        return self.scale

    def warm_up(self) -> None:
        """Load (or, right after an install, compile) every kernel a control tick calls, now: a first
        call in flight stalls the setpoint stream, and a pause longer than COM_OF_LOSS_T makes PX4
        leave offboard. Uses a throw-away sensor so the real noise stream is untouched."""
        sensors = SimulatedSensors(0, self.i, self.s.fleet.agent_count, 1.0, True, None)
        reading = sensors.read(self.truth.sample(0.0), np.zeros(2))
        p = self.params
        shrink_step(1.0, 1.0, reading.nearest_edge_m, p.shrink_zeta, p.shrink_d0_m, p.shrink_hysteresis_m,
                    p.shrink_rate_per_s, p.period_s)
        me = Perception(np.zeros(2), np.zeros(2), reading.psi, reading.source_range_m, reading.obstacle_centres_m,
                        reading.obstacle_radii_m, reading.perceived)
        nbrs = neighbour_data(self.slots, self.slot_offsets, {}, 0.0)
        agent_tick(me, self.offset, nbrs, AgentMemory.zeros(), 1.0, self.params)
        reference = ReferenceModel(1.0, 1.0)
        reference.observe((0.0, 0.0), (0.0, 0.0))
        reference.step((0.0, 0.0), 0.01)
        reference.lead((0.0, 0.0), 0.005)

    def _check_offboard(self) -> None:
        """Flying the law needs the vehicle in offboard (PX4) / guided (ArduPilot); a failsafe ends it."""
        hb = self.client.heartbeat
        quirks = self.client.quirks
        if hb is not None and quirks is not None and not quirks.is_mode(hb.custom_mode, ModeKind.OFFBOARD):
            raise AgentError(f"agent {self.i}: vehicle left {ModeKind.OFFBOARD.name.lower()} mode "
                             f"(now {quirks.mode_name(hb.custom_mode)}; {self.client.last_statustext or 'no message'})")

    def _control(self, t_s: float, tick: int | None, stamp_ms: int | None, now_s: float | None = None,
                 truth_t_s: float | None = None) -> None:
        """One tick of the law from the current telemetry and the truth at ``truth_t_s`` (default
        ``t_s``); sends the setpoint."""
        c_a = time.thread_time()
        self._check_offboard()
        t_a = self.clock()
        pos, vel, down = self._position(now_s)
        law_vel = self._law_velocity(t_s, pos, vel)
        reading = self.sensors.read(self.truth.sample(t_s if truth_t_s is None else truth_t_s), pos)
        if self.i == 1:
            p = self.params
            self.scale, self.shrink_target = shrink_step(self.scale, self.shrink_target, reading.nearest_edge_m,
                                                         p.shrink_zeta, p.shrink_d0_m, p.shrink_hysteresis_m,
                                                         p.shrink_rate_per_s, p.period_s)
        e = self.memory.consensus_error
        self.bus.publish_state(AgentState(
            agent_id=self.i, seq=self.seq & 0xFFFFFFFF, tick=-1 if tick is None else tick, t_s=t_s,
            pos_m=(float(pos[0]), float(pos[1])), vel_m_s=(float(vel[0]), float(vel[1])), psi=float(reading.psi),
            consensus_error=(float(e[0]), float(e[1])), scale=self.scale, phase=int(AgentPhase.RUN),
        ))
        self.seq += 1
        t_b, c_b = self.clock(), time.thread_time()
        if tick is not None:
            missing = self.bus.wait_neighbours_at(tick, self.cfg.neighbour_timeout_s,
                                                  leader=self.i != 1 and 1 not in self.slots)
            snapshot = self.bus.snapshot()
            nbrs = neighbour_data(self.slots, self.slot_offsets, snapshot, t_s, tick=tick)
        else:
            missing = frozenset()
            snapshot = self.bus.snapshot()
            nbrs = neighbour_data(self.slots, self.slot_offsets, snapshot, t_s, now_s=now_s, max_age_s=self.s.fleet.max_age_s)
            ages = [now_s - r.received_at_s for j, r in snapshot.items() if j in self.slots and now_s is not None]
            fresh = [a for a in ages if a <= self.s.fleet.max_age_s]
            if fresh:
                self.worst_age_s = max(self.worst_age_s, max(fresh))
        scale = self._leader_scale(tick, snapshot)
        t_c, c_c = self.clock(), time.thread_time()
        me = Perception(pos, law_vel, reading.psi, reading.source_range_m, reading.obstacle_centres_m,
                        reading.obstacle_radii_m, reading.perceived)
        out = agent_tick(me, self.offset, nbrs, self.memory, scale, self.params)
        self.memory = out.memory
        live = int(np.count_nonzero(nbrs.valid))
        if live < 2 or missing:
            self.degraded_ticks += 1
            if self.clock() - self._last_status > 1.0:
                self._set_phase(AgentPhase.RUN, f"{live} of {len(self.slots)} neighbours"
                                + ("; too few for a gradient, holding the last estimate" if live < 2 else ""))
        u = out.accel_m_s2
        sent = self._send(u, vel, down, stamp_ms)
        self.ticks += 1
        t_d, c_d = self.clock(), time.thread_time()
        if self.tick_log is not None:
            ages = [t_s - snapshot[j].state.t_s if j in snapshot else None for j in self.slots]
            self.tick_log.record(t_s, -1 if tick is None else tick, self.phase.label, pos, vel, u, sent, scale, live, ages)
        self.latency_s.append(t_d - t_a)
        self.timing["sense_publish"] += t_b - t_a
        self.timing["neighbours"] += t_c - t_b
        self.timing["law_send"] += t_d - t_c
        cpu = self.cpu
        cpu["sense_publish"] += c_b - c_a
        cpu["neighbours"] += c_c - c_b
        cpu["law_send"] += c_d - c_c
        cpu["tick_log"] += time.thread_time() - c_d

    def _drag(self, params: dict[str, float | None]) -> tuple[float, str]:
        """The linear drag the reference form feeds forward, and where it came from."""
        configured = self.s.fleet.vehicles.drag_per_s
        if configured is not None:
            return configured, "fleet.vehicles.drag_per_s"
        kdv, mass = (params.get(name) for name in SIH_DRAG_PARAMS)
        if kdv is not None and mass:
            return kdv / mass, "SIH_KDV / SIH_MASS (PX4 SIH)"
        return 0.0, "none known (the autopilot's velocity integrator takes it)"

    @property
    def _flies_reference(self) -> bool:
        return self.form is not None and self.form.form is SetpointForm.REFERENCE

    def _law_velocity(self, t_s: float, pos: np.ndarray, vel: np.ndarray) -> np.ndarray:
        """The velocity the law damps: the vehicle's, or (reference form) the reference's, advanced
        over the time since the last tick under the acceleration commanded then."""
        if not self._flies_reference:
            return vel
        ref = self.reference
        if ref.pos is not None and self._last_t_s is not None:
            ref.step(self._last_u, t_s - self._last_t_s)
            ref.integrate_trim(t_s - self._last_t_s)
        if ref.observe((float(pos[0]), float(pos[1])), (float(vel[0]), float(vel[1]))):
            log.warning("agent %d: vehicle %.1f m off the reference; reference put back on it", self.i, REFERENCE_LEASH_M)
        self._last_t_s = t_s
        return np.array(ref.vel)

    def _send(self, u: np.ndarray, vel: np.ndarray, down: float, stamp_ms: int | None) -> tuple[float, float]:
        """The law's acceleration ``u`` to the autopilot in this flight's setpoint form; returns the
        horizontal velocity sent."""
        tc = self.params.period_s
        self._last_u = (float(u[0]), float(u[1]))
        if self._flies_reference:
            (pn, pe), (vn, ve) = self.reference.lead(self._last_u, tc / 2)
            drag = self.drag_per_s
            trim_n, trim_e = self.reference.trim
            self.client.send_trajectory((pn - self.spawn[0], pe - self.spawn[1], -self.altitude),
                                        (vn + trim_n, ve + trim_e, 0.0), (u[0] + drag * vn, u[1] + drag * ve, 0.0),
                                        time_boot_ms=stamp_ms)
            return vn + trim_n, ve + trim_e
        vz = max(-1.0, min(1.0, 1.0 * (-self.altitude - down)))  # altitude is the vehicle's, a gentle P
        sent = (float(vel[0] + u[0] * tc), float(vel[1] + u[1] * tc))
        self.client.send_setpoint((*sent, vz), (u[0], u[1], 0.0), time_boot_ms=stamp_ms)
        return sent

    def run_lockstep(self, first: ClockTick) -> None:
        """Fly tick after tick, each begun by the telemetry of its vehicle time (module docstring),
        until the world says the run is over."""
        ticks = LockstepTicks(int(round(first.vehicle_time_s * 1e6)), int(round(self.params.period_s * 1e6)), first.tick)

        def finished() -> bool:
            return (t := self.bus.latest_tick()) is not None and t.finished

        def tick_in() -> bool:
            return (p := self.client.position) is not None and p.time_boot_ms >= ticks.stamp_ms

        while True:
            t_wait, c_wait = self.clock(), time.thread_time()
            self._wait(lambda: tick_in() or finished(), self.cfg.neighbour_timeout_s * 5, f"telemetry of tick {ticks.k}")
            # the telemetry first: a tick's datagram is in our socket before the world can say the
            # run is over (it says so after the leader's state of that tick, or after stepping its
            # last), so read the socket once more after the news; flying that tick keeps every
            # run's last tick, and every companion's counters, the same
            if not tick_in():
                self.client.poll()
                if not tick_in():
                    return
            p = self.client.position
            assert p is not None
            ticks.catch_up(p.time_boot_ms)  # a tick the world stepped on without us (it waited out its loss timeout)
            self.timing["inputs"] += self.clock() - t_wait
            self.cpu["inputs"] += time.thread_time() - c_wait
            self._control(ticks.k * self.params.period_s, ticks.k, ticks.stamp_ms)
            ticks.next()

    def run_realtime(self, first: ClockTick) -> None:
        if self.cfg.rt_priority:
            refused = enter_fifo(self.cfg.rt_priority)
            if refused:
                log.warning("agent %d: %s", self.i, refused)
        try:
            self._fly_realtime(first)
        finally:
            leave_fifo()

    def _fly_realtime(self, first: ClockTick) -> None:
        received = self.bus.latest_tick_received_s()
        release = (self.clock() if received is None else received) - first.t_s
        period = self.params.period_s
        k = max(0, int(first.t_s / period))  # a restarted companion joins at the fleet's current tick
        while True:
            deadline = release + k * period
            c_wait = time.thread_time()
            while (left := deadline - self.clock()) > 0:
                self.client.poll()
                self._select(left)
            self.client.poll()
            self.client.check_alive()
            self.cpu["inputs"] += time.thread_time() - c_wait
            tick = self.bus.latest_tick()
            if tick is not None and tick.finished:
                return
            now = self.clock()
            self._control(now - release, None, None, now_s=now, truth_t_s=self._world_time_s(now))
            due = int((self.clock() - release) / period) + 1
            self.missed_ticks += max(0, due - (k + 1))
            k = max(k + 1, due)  # skip ticks we were late for

    def _world_time_s(self, now_s: float) -> float | None:
        """Realtime: the world's flight time now (its last tick's, on the vehicles' clock, run on by
        ours since it came), the time the truth is sensed at; None before a released tick."""
        tick, received = self.bus.latest_tick(), self.bus.latest_tick_received_s()
        if tick is None or received is None or not tick.released:
            return None
        return tick.t_s + (now_s - received)

    def bring_down(self) -> None:
        self._set_phase(AgentPhase.HOLD)
        machine = Shutdown(self.client, BringUpConfig(vehicle_clock=self.cfg.clock == "lockstep"), self._on_status)
        self._run_machine(machine, lambda: machine.phase in (Phase.DISARMED, Phase.FAILED), 90.0)
        if machine.phase is Phase.FAILED:
            raise AgentError(f"agent {self.i}: landing failed: {machine.error}")
        self._set_phase(AgentPhase.DONE)

    def run(self) -> None:
        try:
            self.warm_up()
            self.client.discard_queued()  # telemetry that waited in the socket during the warm-up is stale
            self.bring_up()
            first = self.hold_until_release()
            self._set_phase(AgentPhase.RUN)
            if self.cfg.clock == "lockstep":
                self.run_lockstep(first)
            else:
                self.run_realtime(first)
            lat = np.array(self.latency_s or [0.0]) * 1e3
            log.info("agent %d: run over after %d ticks (%d with missing neighbours, %d missed, %d on stale telemetry); "
                     "sample-to-setpoint ms p50 %.3f p99 %.3f; worst neighbour age %.4f s; ms per tick: %s", self.i, self.ticks,
                     self.degraded_ticks, self.missed_ticks, self.stale_telemetry_ticks, np.percentile(lat, 50), np.percentile(lat, 99), self.worst_age_s,
                     {k: round(1e3 * v / max(self.ticks, 1), 3) for k, v in self.timing.items()})
            log.info("agent %d: control thread CPU ms per tick: %s", self.i,
                     {k: round(1e3 * v / max(self.ticks, 1), 4) for k, v in self.cpu.items()})
            if self._flies_reference:
                ref = self.reference
                log.info("agent %d: reference tracking %s", self.i, json.dumps(
                    {"rms_m": round(ref.rms_error_m, 3), "max_m": round(ref.max_error_m, 3), "re_anchored": ref.re_anchored,
                     "trim_m_s": [round(x, 3) for x in ref.trim]}))
            self.bring_down()
            if self.client.signing is not None:
                log.info("agent %d: MAVLink signing: %d telemetry frames dropped for their signature",
                         self.i, self.client.signing.rejected)
        except (MavlinkError, AgentError) as exc:
            text = f"vehicle lost: {exc}" if isinstance(exc, VehicleLost) else str(exc)
            self._set_phase(AgentPhase.FAILED, text)
            raise AgentError(text) from None
        finally:
            # what was received and dropped, by reason, as JSON (also after a failure: it may say why)
            log.info("agent %d: bus counters %s", self.i, json.dumps(dict(sorted(self.bus.counters.items()))))
            log.info("agent %d: mavlink counters %s", self.i, json.dumps(dict(sorted(self.client.counters.items()))))

    def close(self) -> None:
        closers = (self.tick_log.close,) if self.tick_log is not None else ()
        for closer in (*closers, self.bus.close, self.client.close, self.selector.close, self.wakeup.close):
            try:
                closer()
            except Exception:  # noqa: BLE001 - closing must never raise
                pass

