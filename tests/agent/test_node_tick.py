"""One control tick of AgentNode (agent/node.py), lockstep and realtime, in milliseconds.

No socket, no Zenoh: the bus is the in-memory hub, the vehicle a fake client, time a fake clock.
Each tick's setpoint is checked against the pure law (core/law.py) fed the same inputs.
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np
import pytest

from helpers import SCENARIOS, assert_vec_close
from mass_fleet.agent.node import AgentConfig, AgentNode
from mass_fleet.agent.sensor import SimulatedSensors
from mass_fleet.comms.memory import InMemoryBus
from mass_fleet.comms.messages import AgentPhase, AgentState, ClockTick
from mass_fleet.config import build, load_scenario
from mass_fleet.config.models import Scenario
from mass_fleet.core.law import AgentMemory, NeighbourData, Perception, agent_tick
from mass_fleet.mavlink.vehicle import LocalPosition
from mass_fleet.world.truth import GroundTruth

FLEET = "tick"
ME = 2
"""Agent 2 of the wheel: neighbours 1 (the leader), 3 and 7."""
SPAWN_M = (5.0, 0.0)


class FakeClock:
    def __init__(self, t_s: float) -> None:
        self.t_s = t_s

    def __call__(self) -> float:
        return self.t_s


@dataclass(frozen=True)
class Setpoint:
    vel_ned: tuple[float, ...]
    accel_ned: tuple[float, ...]
    time_boot_ms: int | None
    sent_at_s: float


class FakeVehicle:
    """The part of VehicleClient a control tick uses, without a socket: the test sets the telemetry,
    setpoints are recorded, and each poll lets ``poll_s`` of the fake clock pass (time passes
    while the node waits on its vehicle)."""

    def __init__(self, clock: FakeClock, position: LocalPosition, poll_s: float = 0.0) -> None:
        self.clock, self.position, self.poll_s = clock, position, poll_s
        self.heartbeat = None
        """No heartbeat: the offboard check has nothing to refuse."""
        self.quirks = None
        self.signing = None
        self.counters: Counter[str] = Counter()
        self.setpoints: list[Setpoint] = []
        self.on_setpoint: Callable[[], None] = lambda: None

    def fileno(self) -> int:
        return -1

    def poll(self) -> int:
        self.clock.t_s += self.poll_s
        return 0

    def check_alive(self) -> None:
        pass

    def send_setpoint(self, vel_ned: tuple[float, ...], accel_ned: tuple[float, ...], yaw: float | None = None,
                      time_boot_ms: int | None = None) -> None:
        self.setpoints.append(Setpoint(tuple(map(float, vel_ned)), tuple(map(float, accel_ned)), time_boot_ms,
                                       self.clock()))
        self.on_setpoint()

    def close(self) -> None:
        pass


@pytest.fixture(scope="module")
def scenario() -> Scenario:
    # some sensor noise, so a tick that read its sensors twice (or not at all) shows
    return load_scenario(SCENARIOS / "static_mapf.yaml", ["source.sensor_noise=0.05"])


@pytest.fixture
def bus() -> Iterator[InMemoryBus]:
    hub = InMemoryBus()
    yield hub
    hub.close()


def neighbour_state(agent_id: int, tick: int, t_s: float, pos_m: tuple[float, float], psi: float,
                    scale: float = 1.0) -> AgentState:
    return AgentState(agent_id=agent_id, seq=0, tick=tick, t_s=t_s, pos_m=pos_m, vel_m_s=(0.4, -0.2), psi=psi,
                      consensus_error=(0.01, -0.02), scale=scale, phase=int(AgentPhase.RUN))


def law_setpoint(s: Scenario, pos: np.ndarray, vel: np.ndarray, down_m: float, t_s: float, truth_t_s: float,
                 used: dict[int, AgentState], scale: float) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """The setpoint the pure law gives agent ME at ``pos``/``vel`` with the neighbour states ``used``."""
    slots = [j + 1 for j in build.scenario_graph(s).neighbours[ME - 1]]
    offsets = build.formation_offsets(s)
    params = build.law_params(s)
    sensors = SimulatedSensors(s.run.seed, ME, s.fleet.agent_count, s.source.sensor_noise, s.source.range_beacon,
                               s.fleet.sensing_range_m)
    reading = sensors.read(GroundTruth(s).sample(truth_t_s), pos)
    k = len(slots)
    sample, now_pos, errors, psi, valid = np.zeros((k, 2)), np.zeros((k, 2)), np.zeros((k, 2)), np.zeros(k), np.zeros(k, bool)
    for slot, j in enumerate(slots):
        if (st := used.get(j)) is not None:
            valid[slot], sample[slot], psi[slot], errors[slot] = True, st.pos_m, st.psi, st.consensus_error
            now_pos[slot] = np.array(st.pos_m) + np.array(st.vel_m_s) * (t_s - st.t_s)
    nbrs = NeighbourData(sample, psi, now_pos, errors, offsets[[j - 1 for j in slots]], valid)
    me = Perception(pos, vel, reading.psi, reading.source_range_m, reading.obstacle_centres_m, reading.obstacle_radii_m,
                    reading.perceived)
    u = agent_tick(me, offsets[ME - 1], nbrs, AgentMemory.zeros(), scale, params).accel_m_s2
    assert np.hypot(*u) > 0.1  # a law that commands nothing would pass any wiring
    tc = params.period_s
    vz = max(-1.0, min(1.0, -s.fleet.altitude_m - down_m))
    return (vel[0] + u[0] * tc, vel[1] + u[1] * tc, vz), (u[0], u[1], 0.0)


def test_that_a_lockstep_tick_flies_the_law_and_does_not_wait_for_a_dead_neighbour(scenario: Scenario,
                                                                                   bus: InMemoryBus) -> None:
    # given agent 2 in lockstep, released at tick 3 (vehicle time 12 s), its telemetry of that tick in
    clock = FakeClock(100.0)
    telemetry = LocalPosition(12_000, 0.4, -0.3, -9.5, 0.2, 0.1, 0.0, received_s=100.0)
    vehicle = FakeVehicle(clock, telemetry)
    config = AgentConfig(agent_id=ME, vehicle_url="udpin://127.0.0.1:9", clock="lockstep", spawn_m=SPAWN_M)
    node = AgentNode(scenario, config, bus, FLEET, clock=clock, vehicle=vehicle)
    watcher = bus.supervisor_endpoint(FLEET, clock=clock)
    world = bus.world_endpoint(FLEET)
    one, three = (bus.agent_endpoint(FLEET, j, [ME]) for j in (1, 3))  # alive; 7 never comes up
    first = ClockTick(tick=3, t_s=0.03, released=True, vehicle_time_s=12.0)
    world.publish_tick(first)
    states = {1: neighbour_state(1, 3, 0.03, (0.3, 0.2), 40.0, scale=0.9), 3: neighbour_state(3, 3, 0.03, (2.6, 4.5), 41.5)}
    one.publish_state(states[1])
    three.publish_state(states[3])
    # and the world ends the run once the tick's setpoint is out
    vehicle.on_setpoint = lambda: world.publish_tick(ClockTick(4, 0.04, True, 12.01, finished=True))
    # and what the law gives for that tick (computed first: it also compiles the kernels, on a cold cache)
    pos, vel = np.array(SPAWN_M) + [0.4, -0.3], np.array([0.2, 0.1])
    vel_ned, accel_ned = law_setpoint(scenario, pos, vel, -9.5, 0.03, 0.03, states, scale=0.9)
    try:
        # when it flies
        started, cpu_before = time.monotonic(), time.thread_time()
        node.run_lockstep(first)
        waited_s, cpu_s = time.monotonic() - started, time.thread_time() - cpu_before
        # then one setpoint, stamped with the tick's vehicle time, is the law's for that tick
        assert [sp.time_boot_ms for sp in vehicle.setpoints] == [12_000]
        assert_vec_close(vehicle.setpoints[0].vel_ned, vel_ned, atol=1e-12)
        assert_vec_close(vehicle.setpoints[0].accel_ned, accel_ned, atol=1e-12)
        # and its state of tick 3 is on the bus, measured where the vehicle is
        mine = watcher.snapshot()[ME].state
        assert (mine.tick, mine.seq, mine.t_s, mine.phase) == (3, 0, 0.03, int(AgentPhase.RUN))
        assert_vec_close(mine.pos_m, pos, atol=1e-12)
        # and neighbour 7, with no liveliness token, was not waited for: the tick counts as degraded
        assert waited_s < config.neighbour_timeout_s / 2
        assert (node.ticks, node.degraded_ticks) == (1, 1)
        assert watcher.statuses()[ME].text == "2 of 3 neighbours"
        # and the control thread's CPU is counted by part of the tick, each part once: the parts
        # that compute took some, and together no more than the thread spent in the run
        assert set(node.cpu) == {"inputs", "sense_publish", "neighbours", "law_send", "tick_log"}
        assert min(node.cpu.values()) >= 0.0
        assert node.cpu["sense_publish"] > 0.0 and node.cpu["law_send"] > 0.0
        assert sum(node.cpu.values()) <= cpu_s
    finally:
        for endpoint in (one, three, world, watcher):
            endpoint.close()
        node.close()


def test_that_a_realtime_tick_flies_the_law_without_a_stale_neighbour(scenario: Scenario, bus: InMemoryBus) -> None:
    # given agent 2 in realtime; each poll of its vehicle lets one control period pass
    period_s = build.law_params(scenario).period_s
    clock = FakeClock(99.0)
    vehicle = FakeVehicle(clock, LocalPosition(2_000, 0.4, -0.3, -9.5, 0.2, 0.1, 0.0, received_s=100.0), period_s)
    config = AgentConfig(agent_id=ME, vehicle_url="udpin://127.0.0.1:9", clock="realtime", spawn_m=SPAWN_M)
    node = AgentNode(scenario, config, bus, FLEET, clock=clock, vehicle=vehicle)
    watcher = bus.supervisor_endpoint(FLEET, clock=clock)
    world = bus.world_endpoint(FLEET)
    one, three = (bus.agent_endpoint(FLEET, j, [ME]) for j in (1, 3))
    # and neighbour 3's state a second old by the tick (older than max_age_s), the leader's fresh
    states = {3: neighbour_state(3, -1, 1.0, (2.6, 4.5), 41.5)}
    three.publish_state(states[3])
    clock.t_s = 99.99
    states[1] = neighbour_state(1, -1, 1.99, (0.3, 0.2), 40.0, scale=0.9)
    one.publish_state(states[1])
    # and the world's tick of flight time 2 s, received at 100 s
    clock.t_s = 100.0
    first = ClockTick(tick=200, t_s=2.0, released=True, vehicle_time_s=2.0)
    world.publish_tick(first)
    clock.t_s = 99.995
    vehicle.on_setpoint = lambda: world.publish_tick(ClockTick(201, 2.01, True, 2.01, finished=True))
    try:
        # when it flies
        node.run_realtime(first)
        # then one unstamped setpoint is the law's at the time it was sent, from the telemetry run on to then
        [sent] = vehicle.setpoints
        assert sent.time_boot_ms is None
        now_s = sent.sent_at_s
        release_s = 100.0 - first.t_s
        age_s = now_s - 100.0  # the telemetry was received at 100 s
        assert age_s > 0
        vel = np.array([0.2, 0.1])
        pos = np.array(SPAWN_M) + [0.4, -0.3] + vel * age_s
        vel_ned, accel_ned = law_setpoint(scenario, pos, vel, -9.5, now_s - release_s, first.t_s + (now_s - 100.0),
                                          {1: states[1]}, scale=0.9)
        assert_vec_close(sent.vel_ned, vel_ned, atol=1e-12)
        assert_vec_close(sent.accel_ned, accel_ned, atol=1e-12)
        # and its state is on the bus, as a realtime one
        mine = watcher.snapshot()[ME].state
        assert (mine.tick, mine.seq) == (-1, 0)
        assert_vec_close(mine.pos_m, pos, atol=1e-12)
        # and with one fresh neighbour the tick is degraded, and says why
        assert (node.ticks, node.degraded_ticks) == (1, 1)
        assert watcher.statuses()[ME].text == "1 of 3 neighbours; too few for a gradient, holding the last estimate"
    finally:
        for endpoint in (one, three, world, watcher):
            endpoint.close()
        node.close()

