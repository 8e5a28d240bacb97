"""The world process: publishes ground truth and the clock, releases the fleet, ends the run.

Lockstep (``--clock lockstep``), one tick k -> k+1 of period Tc (DESIGN.md, "One lockstep tick"):
1. each companion, once its telemetry is stamped with tick k's vehicle time (the release tick's
   vehicle time + k Tc), senses the truth at t_k (computed from the scenario: world/truth.py),
   publishes its tick-k state, waits for its neighbours' tick-k states, runs the law and sends its
   setpoint;
2. ``step`` on the vehicle simulator's control channel waits until every vehicle has its tick-k
   setpoint, then integrates to t_{k+1} and emits telemetry stamped t_{k+1}: that telemetry is
   tick k+1 for the companions.
The world publishes a ClockTick only at release and at the end: one sample a tick fewer for every
companion than a tick message would cost (issue 16), and the vehicles' telemetry says it anyway.
Nothing waits on wall time but the loss timeouts and, with ``up --speedup``, each tick's deadline
at that pace; neither changes what is computed, so the run is deterministic.

Realtime (``--clock realtime``): the vehicles keep their own clock; the world publishes the tick
(the flight time on the vehicles' clock) and the truth at TICK_RATE_HZ, for late joiners, the
companions' truth clock and observers, and judges the capture at the control rate.

Before release (both clocks) the vehicles' clock runs at wall speed while the companions bring
their vehicles up; at release in lockstep the simulator places every vehicle exactly at its start.
"""

from __future__ import annotations

import json
import logging
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from mass_fleet.comms.bus import Bus
from mass_fleet.comms.endpoints import SupervisorEndpoint
from mass_fleet.comms.messages import AgentPhase, ClockTick, WorldTruth
from mass_fleet.config.models import Scenario
from mass_fleet.errors import MassFleetError
from mass_fleet.world.states_log import StatesLog
from mass_fleet.world.truth import GroundTruth
from mass_fleet.world.vehicle_clock_limit import PRE_RELEASE_SPEEDUP, WallPace, wait_limit
from mass_fleet.world.vehicle_control import VehicleControl, VehicleControlError

log = logging.getLogger("mass_fleet.world")
CAPTURE_CONFIRM_S = 0.5
"""Realtime: how far the fleet flies on, by the vehicles' clock, after the world sees the capture.
The leader reports its telemetry propagated to the moment it publishes, so the world sees the
capture a little before the vehicle is really there, and well before it when the vehicle simulator
is starved of CPU and its clock stalls; ending the law there would brake the vehicle short of the
radius, and the truth log would rightly say "not reached". The figures stop at the truth's own
capture, so the extra flight never counts."""
OFFBOARD_WAIT_S = 1.0
"""Lockstep bring-up and landing: the longest one step waits for a companion's setpoint (wall
seconds); a companion that stays silent longer is left to its vehicle's failsafe."""
OFFBOARD_SLACK_S = 0.25
"""Lockstep bring-up and landing: a step waits for a companion in OFFBOARD only once its newest
setpoint would be older than this (vehicle seconds; PX4's COM_OF_LOSS_T is 1 s). Waiting for a
setpoint every step held the climb to about the flight's own speed instead of PRE_RELEASE_SPEEDUP."""
LOCKSTEP_LOSS_TIMEOUT_S = 15.0
"""Lockstep: how long a tick waits for a live companion's setpoint (and the leader's state) before
counting it late. Longer than a companion's own wait for a neighbour (AgentConfig), so that one
which waited out a slow neighbour still answers the tick; a dead companion's token is gone at
once and it is not waited for."""
TICK_RATE_HZ = 10.0
"""Realtime, and lockstep before release and after the end (by the vehicles' clock): how often the
world publishes its tick (and truth). Nothing a companion does per control tick waits for it."""
Clock = Literal["realtime", "lockstep"]


class WorldError(MassFleetError):
    pass


class WorldStopped(BaseException):
    """Raised from the SIGTERM/SIGINT handler of the world process, so that world.json is still written."""


@dataclass
class WorldRecord:
    """What the world saw, for the result (written as ``world.json``)."""

    clock: Clock
    tick_period_s: float
    release_vehicle_time_s: float | None = None
    release_wall_time_s: float | None = None
    end_reason: str = "not released"
    ticks: int = 0
    end_t_s: float = 0.0
    captured_t_s: float | None = None
    """When the world saw agent 1 inside the capture radius, in seconds since release on the
    vehicles' clock (realtime without a vehicle simulator: the wall clock's). A realtime run ends
    CAPTURE_CONFIRM_S later."""
    end_vehicle_time_s: float | None = None
    """Realtime with a vehicle simulator: its clock when the run ended (the result's truth ends there)."""
    scale: list[tuple[float, float]] = field(default_factory=list)
    """(t_s, agent 1's scale) at the first tick and at each tick where it changed: the scale
    in force at ``t`` is that of the last entry before it (a list per tick grew with the run)."""
    late_setpoints: dict[int, int] = field(default_factory=dict)
    """sysid -> ticks whose setpoint did not arrive in time."""
    missing_agents: list[int] = field(default_factory=list)
    wall_s: float = 0.0
    speedup: float | None = None
    """Lockstep: the flight held to at most this many times real time (``up --speedup``); None: as fast as it goes."""
    time_per_tick_ms: dict[str, float] = field(default_factory=dict)
    """Lockstep: where the conductor's wall time went, per tick (publish, step, capture check)."""

    def write(self, path: Path) -> None:
        doc: dict[str, Any] = {"schema": "mass-fleet/world/1", **self.__dict__}
        doc["late_setpoints"] = {str(k): v for k, v in self.late_setpoints.items()}
        path.write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")


class World:
    def __init__(self, scenario: Scenario, bus: Bus, fleet: str, clock: Clock, control: VehicleControl | None,
                 states_log: StatesLog | None = None) -> None:
        self.scenario = scenario
        self.ground_truth = GroundTruth(scenario)
        self.field = self.ground_truth.field
        self.world = bus.world_endpoint(fleet)
        # the leader's state decides the capture; the whole fleet's only feeds the states log,
        # needed when no vehicle simulator keeps a truth log (external vehicles)
        self.watch = bus.supervisor_endpoint(fleet, states_of=(1,) if states_log is None else None)
        self.clock = clock
        self.control = control
        self.n = scenario.fleet.agent_count
        self.period_s = scenario.run.control_period_s
        self.period_us = int(round(self.period_s * 1e6))
        self.record = WorldRecord(clock, self.period_s)
        self._steps = 0
        self._steps_per_tick = max(1, round(scenario.run.control_rate_hz / TICK_RATE_HZ))
        self.states_log = states_log
        if clock == "lockstep" and control is None:
            raise WorldError("--clock lockstep needs the vehicle simulator's control channel (--vehicles-control)")

    # ------------------------------------------------------------------ truth

    def truth(self, t_s: float) -> WorldTruth:
        return self.ground_truth.at(t_s)

    def _publish(self, tick: int, t_s: float, vehicle_time_s: float, released: bool, finished: bool = False) -> None:
        self.world.publish_truth(self.truth(max(t_s, 0.0)))
        self.world.publish_tick(ClockTick(tick, t_s, released, vehicle_time_s, finished))

    def _publish_now(self) -> bool:
        """Lockstep, before release and after the end: every step for TICK_RATE_HZ of the vehicles'
        clock. Counted in steps, not wall seconds, so that a run's companions get the same ticks
        every time (test_fleet_fuzz compares their counters with a clean run's)."""
        self._steps += 1
        return (self._steps - 1) % self._steps_per_tick == 0

    # ------------------------------------------------------------------ phases

    def _phases(self) -> dict[int, AgentPhase]:
        out = {i: AgentPhase(s.phase) for i, s in self.watch.statuses().items() if s.phase in AgentPhase._value2member_map_}
        for i, r in self.watch.snapshot().items():
            if r.state.phase in AgentPhase._value2member_map_:
                out[i] = max(out.get(i, AgentPhase.STARTING), AgentPhase(r.state.phase))
        return out

    def _failed(self) -> list[int]:
        return sorted(i for i, p in self._phases().items() if p == AgentPhase.FAILED)

    def _vehicle_time_s(self) -> float:
        assert self.control is not None
        return self.control.time_us() / 1e6

    def wait_until_ready(self, timeout_s: float) -> None:
        """Keep the clock going until every agent holds at its start.

        Realtime: for ``timeout_s``. Lockstep: as long as that would take at the pre-release pace,
        on the vehicles' clock (vehicle_clock_limit.py): a machine short of CPU slows the bring-up,
        it does not fail it."""
        limit = wait_limit(self.clock, timeout_s, time.monotonic())
        pace = self._pre_release_pace()
        vehicle_s: float | None = None
        moved = False
        while True:
            phases = self._phases()
            if len(phases) == self.n and all(p == AgentPhase.READY for p in phases.values()):
                return
            if failed := self._failed():
                statuses = self.watch.statuses()
                why = "; ".join(f"agent {i}: {statuses[i].text}" for i in failed if i in statuses and statuses[i].text)
                raise WorldError(f"agent(s) {failed} failed during bring-up" + (f" ({why})" if why else ""))
            if over := limit.exceeded(time.monotonic(), vehicle_s, moved):
                waiting = {i: phases.get(i, AgentPhase.STARTING).label for i in range(1, self.n + 1) if phases.get(i) != AgentPhase.READY}
                raise WorldError(f"agents not ready after {over}: {waiting}")
            if self.clock == "lockstep":
                vt = self._step_companions_in_offboard()
                moved, vehicle_s = vt / 1e6 != vehicle_s, vt / 1e6
                if self._publish_now():
                    self._publish(-1, -1.0, vt / 1e6, released=False)
                time.sleep(pace.wait_s(time.monotonic()))
            else:
                self._publish(-1, -1.0, 0.0, released=False)
                self.watch.wait(lambda s: False, 0.1)

    def _pre_release_pace(self) -> WallPace:
        """Lockstep, before release and after the end: the vehicles' clock at PRE_RELEASE_SPEEDUP."""
        return WallPace.at_speedup(self.period_s, PRE_RELEASE_SPEEDUP, time.monotonic())

    def _step_companions_in_offboard(self) -> int:
        """Lockstep, before release and after the end: one step of the vehicles' clock, waiting for
        a setpoint from every live companion whose vehicle is in OFFBOARD and whose newest setpoint
        would otherwise be older than OFFBOARD_SLACK_S. The clock runs ahead of the wall clock here
        (PRE_RELEASE_SPEEDUP); without the wait, a companion short of CPU for a quarter of a second
        let its vehicle pass COM_OF_LOSS_T and fail safe in the climb."""
        assert self.control is not None
        alive = sorted(self.watch.alive_agents() & set(range(1, self.n + 1)))  # agent i flies sysid i
        vt, _ = self.control.step(self.period_us, [], OFFBOARD_WAIT_S, await_offboard=alive,
                                  offboard_slack_us=int(OFFBOARD_SLACK_S * 1e6))
        return vt

    def release(self, spawn_to_start: list[tuple[float, float]]) -> float:
        """Lockstep: place every vehicle exactly at its start, step once; returns the release vehicle time."""
        altitude = self.scenario.fleet.altitude_m
        if self.clock == "lockstep":
            assert self.control is not None
            for i, (n, e) in enumerate(spawn_to_start):
                self.control.place(i + 1, n, e, -altitude)
            vt, _ = self.control.step(self.period_us, [], 1.0)
            release = vt / 1e6
        else:
            release = self._vehicle_time_s() if self.control is not None else 0.0
        self.record.release_vehicle_time_s = release
        self.record.release_wall_time_s = time.time()
        return release

    def _captured(self, t_s: float, tick: int, timeout_s: float) -> bool:
        """Agent 1's state of this tick (its telemetry position) within the capture radius."""
        self.watch.wait(lambda s: (r := s.snapshot().get(1)) is not None and r.state.tick >= tick, timeout_s)
        leader = self.watch.snapshot().get(1)
        if leader is None:
            return False
        if not self.record.scale or self.record.scale[-1][1] != leader.state.scale:
            self.record.scale.append((round(leader.state.t_s, 9), leader.state.scale))
        c = self.field.centre(t_s)
        return math.hypot(leader.state.pos_m[0] - c[0], leader.state.pos_m[1] - c[1]) <= self.scenario.run.capture_radius_m

    def run_lockstep(self, release_vehicle_time_s: float, loss_timeout_s: float, speedup: float | None = None) -> None:
        """Tick by tick: the capture is judged on the leader's tick-k state *before* tick k is
        stepped, when no later state of it can exist (a companion begins tick k+1 as soon as the
        step's telemetry is in); a captured tick is not stepped, so no companion begins another
        before it hears the run is over (``wind_down``), and a run ends the same way every time.
        With ``speedup`` each tick waits for its deadline at that pace too (only the wall time changes)."""
        assert self.control is not None
        sysids = list(range(1, self.n + 1))
        total = int(round(self.scenario.run.duration_s / self.period_s))
        k = 0
        t0 = time.monotonic()
        pace = None if speedup is None else WallPace.at_speedup(self.period_s, speedup, t0)
        self.record.speedup = speedup
        spent = {"publish": 0.0, "step": 0.0, "capture": 0.0}
        while k < total:
            t_s = k * self.period_s
            vehicle_time_us = int(round(release_vehicle_time_s * 1e6)) + k * self.period_us
            a = time.monotonic()
            if k == 0:  # the release; every later tick is the vehicles' telemetry (module docstring)
                self._publish(k, t_s, vehicle_time_us / 1e6, released=True)
            b = time.monotonic()
            captured = self._captured(t_s, k, loss_timeout_s)
            self._log_states(t_s)
            c = time.monotonic()
            if captured and self.scenario.run.stop_at_capture:
                self.record.end_reason, self.record.captured_t_s = "captured", t_s
                break
            awaited = sorted(self.watch.alive_agents() & set(sysids))  # agent i flies vehicle sysid i
            _, late = self.control.step(self.period_us, awaited, loss_timeout_s, stamp_ms=vehicle_time_us // 1000)
            for s in late:
                self.record.late_setpoints[s] = self.record.late_setpoints.get(s, 0) + 1
            k += 1
            self.record.ticks, self.record.end_t_s = k, k * self.period_s  # kept current: a stopped run still has them
            self.record.wall_s = time.monotonic() - t0
            spent["publish"] += b - a
            spent["capture"] += c - b
            spent["step"] += time.monotonic() - c
            self.record.time_per_tick_ms = {name: round(1e3 * v / k, 4) for name, v in spent.items()}
            if pace is not None:
                time.sleep(pace.wait_s(time.monotonic()))
        else:
            self.record.end_reason = "duration"
        self.record.ticks = k
        self.record.end_t_s = k * self.period_s
        self.record.wall_s = time.monotonic() - t0
        self._publish(k, k * self.period_s, release_vehicle_time_s + k * self.period_us / 1e6, released=True, finished=True)

    def _flight_time_s(self, release_vehicle_time_s: float, wall_s: float) -> float:
        """Realtime: seconds since release on the vehicles' clock when a simulator runs them, else
        the wall clock's. A simulator short of CPU falls behind the wall clock; truth moved on the
        wall clock then ran ahead of the physics the result is measured in (the source of a run
        0.4 s behind was 0.4 s further on, and the fleet 'arrived' 1.2 % early)."""
        if self.control is None:
            return wall_s
        try:
            return max(0.0, self._vehicle_time_s() - release_vehicle_time_s)
        except VehicleControlError:  # the simulator is gone: the wall clock is all there is
            return wall_s

    def run_realtime(self, release_vehicle_time_s: float) -> None:
        total = int(round(self.scenario.run.duration_s / self.period_s))
        start = time.monotonic()
        k = 0
        published_t_s = -1.0
        every = max(1, round(self.scenario.run.control_rate_hz / TICK_RATE_HZ))
        while k < total:
            t_s = self._flight_time_s(release_vehicle_time_s, k * self.period_s)
            if k % every == 0 and t_s > published_t_s:  # a stalled vehicle clock has no new truth to tell
                self._publish(k, t_s, release_vehicle_time_s + t_s, released=True)
                published_t_s = t_s
            k += 1
            captured = self._captured(t_s, -1, 0.0)
            self._log_states(t_s)
            self.record.ticks, self.record.end_t_s = k, time.monotonic() - start
            self.record.wall_s = self.record.end_t_s
            if captured and self.scenario.run.stop_at_capture and self.record.captured_t_s is None:
                self.record.end_reason, self.record.captured_t_s = "captured", t_s
            if self.record.captured_t_s is not None and t_s >= self.record.captured_t_s + CAPTURE_CONFIRM_S:
                break  # flown on past the capture by the vehicles' clock (see CAPTURE_CONFIRM_S)
            time.sleep(max(0.0, start + k * self.period_s - time.monotonic()))
        else:
            if self.record.captured_t_s is None:
                self.record.end_reason = "duration"
        self.record.ticks = k
        self.record.end_t_s = time.monotonic() - start
        self.record.wall_s = self.record.end_t_s
        end_t_s = self._flight_time_s(release_vehicle_time_s, self.record.end_t_s)
        if self.control is not None:
            self.record.end_vehicle_time_s = release_vehicle_time_s + end_t_s
        self._publish(k, end_t_s, release_vehicle_time_s + end_t_s, released=True, finished=True)

    def _log_states(self, t_s: float) -> None:
        if self.states_log is not None:
            self.states_log.record(t_s, self.watch.snapshot())

    def wind_down(self, timeout_s: float) -> None:
        """After the end: keep the clock going while the companions land, until they are gone or
        ``timeout_s`` has passed (lockstep: at the pre-release pace, on the vehicles' clock).

        Lockstep: not before every live companion has heard the run is over (HOLD, or beyond): the
        first step's telemetry would otherwise begin one more tick in those that have not."""
        limit = wait_limit(self.clock, timeout_s, time.monotonic())
        k = self.record.ticks
        pace = self._pre_release_pace()
        if self.clock == "lockstep":
            def heard(w: SupervisorEndpoint) -> bool:
                phases = self._phases()
                return all(phases.get(i, AgentPhase.STARTING) >= AgentPhase.HOLD for i in w.alive_agents() if 1 <= i <= self.n)

            if not self.watch.wait(heard, LOCKSTEP_LOSS_TIMEOUT_S):
                log.warning("companions %s did not report the end within %.0f s; landing anyway", sorted(
                    i for i, p in self._phases().items() if p < AgentPhase.HOLD), LOCKSTEP_LOSS_TIMEOUT_S)
        last_vt = None
        while self.watch.alive_agents():
            if self.clock == "lockstep":
                vt = self._step_companions_in_offboard()
                moved, last_vt = vt != last_vt, vt
                if limit.exceeded(time.monotonic(), vt / 1e6, moved):
                    break
                if self._publish_now():
                    self._publish(k, k * self.period_s, vt / 1e6, released=True, finished=True)
                time.sleep(pace.wait_s(time.monotonic()))
            else:
                if limit.exceeded(time.monotonic()):
                    break
                self._publish(k, k * self.period_s, 0.0, released=True, finished=True)
                self.watch.wait(lambda s: not s.alive_agents(), 1.0 / TICK_RATE_HZ)
        self.record.missing_agents = sorted(self.watch.alive_agents())


def spawn_to_start(scenario: Scenario) -> list[tuple[float, float]]:
    """Each vehicle spawns at its agent's start position, so its start in its own frame is the origin."""
    return [(0.0, 0.0)] * scenario.fleet.agent_count


def run_world(scenario: Scenario, bus: Bus, fleet: str, clock: Clock, control: VehicleControl | None, out_dir: Path,
              ready_timeout_s: float = 120.0, loss_timeout_s: float = LOCKSTEP_LOSS_TIMEOUT_S,
              speedup: float | None = None) -> WorldRecord:
    out_dir.mkdir(parents=True, exist_ok=True)
    states = StatesLog(out_dir / "states.csv", scenario.fleet.agent_count) if control is None else None
    world = World(scenario, bus, fleet, clock, control, states)
    try:
        log.info("waiting for %d agents to be ready", world.n)
        world.wait_until_ready(ready_timeout_s)
        release = world.release(spawn_to_start(scenario))
        log.info("released at vehicle time %.3f s", release)
        if clock == "lockstep":
            world.run_lockstep(release, loss_timeout_s, speedup)
        else:
            world.run_realtime(release)
        log.info("run over (%s) at t = %.2f s after %d ticks%s", world.record.end_reason, world.record.end_t_s, world.record.ticks,
                 "" if world.record.captured_t_s is None else f"; captured at t = {world.record.captured_t_s:.2f} s")
        world.wind_down(60.0)
    except WorldStopped as exc:
        if world.record.release_vehicle_time_s is not None and world.record.end_reason == "not released":
            world.record.end_reason = f"stopped ({exc})"  # mid-run; a run that had ended keeps its reason
        log.warning("world stopped by %s at t = %.2f s; writing what it saw", exc, world.record.end_t_s)
        raise
    finally:
        if states is not None:
            states.close()
        world.record.write(out_dir / "world.json")
    return world.record

