"""Faults in flight, each against a real fleet (`mass-fleet up`, realtime, tests/system/small_fleet.yaml):
a companion killed and restarted, a lossy radio link, a Zenoh router restart, a vehicle simulator crash.

Each test states the figure it held; run data (result.json, trajectory.csv, tlogs) must survive all of them.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from external_vehicles import ExternalStubs
from fleet_checks import FleetWatch, log_times, result_of, run_json, sim_result, tlog_frames, up, worst_neighbour_age_s
from helpers import stop_process
from lossy_relay import LossyRelay
from mass_fleet.comms.zenoh_config import free_tcp_endpoint
from mass_fleet.config import build, load_scenario
from mass_fleet.launch.ports import reserve_udp_block

pytestmark = pytest.mark.slow

SMALL = Path(__file__).resolve().parent / "small_fleet.yaml"
LONGER = ("--set", "source.start_m=[40.0, 8.0]")
"""Source 40 m away (~30 s): room for a fault and a recovery before the capture."""
COM_OF_LOSS_T_S = 1.0  # PX4's default, the stub's too


def kill_at(t_s: float, name: str, seen: dict[str, float], *, group: bool) -> Callable[[Path], None]:
    """An ``up`` watcher that SIGKILLs child ``name`` (its whole process group if ``group``) once the
    leader has flown ``t_s``; the wall time of the kill goes to ``seen["killed"]``."""
    def act(out: Path) -> None:
        with FleetWatch(out) as watch:
            watch.wait_sim_time(t_s)
            pid = watch.process(name)["pid"]
            seen["killed"] = time.time()
            (os.killpg if group else os.kill)(pid, signal.SIGKILL)
    return act


def _assert_run_data_kept(out: Path, tlogs: int) -> None:
    assert (out / "result.json").exists() and (out / "trajectory.csv").stat().st_size > 0
    assert len(list((out / "tlogs").glob("*.tlog"))) == tlogs
    assert all(t.stat().st_size > 0 for t in (out / "tlogs").glob("*.tlog"))


@pytest.mark.background  # a realtime flight: tests/background_tests.py
def test_that_a_companion_killed_in_flight_fails_safe_and_rejoins_when_restarted(tmp_path):
    out = tmp_path / "run"
    seen: dict[str, float] = {}
    kill_agent_4 = kill_at(5.0, "agent-4", seen, group=False)
    # given a running fleet whose agent 4 companion is killed 5 s after release (restarts allowed)
    done = up(SMALL, out, "realtime", "--restart-agents", "1", *LONGER, on_start=kill_agent_4)
    # then the fleet still reached the source, and the run says what happened
    assert done.returncode == 0, done.stderr[-3000:]
    result = result_of(out)
    assert result["reached"] and result["collisions"] == [], result
    assert any("agent-4 exited with code -9 in flight; restarting it" in n for n in result["notes"]), result
    killed = seen["killed"]
    # agent 4's vehicle failed safe to Hold within COM_OF_LOSS_T of its last setpoint
    frames = tlog_frames(out / "tlogs" / "vehicle-4.api.tlog", "SET_POSITION_TARGET_LOCAL_NED", "STATUSTEXT")
    last_setpoint = max(f._timestamp for f in frames if f.get_type() == "SET_POSITION_TARGET_LOCAL_NED" and f._timestamp < killed)
    failsafe = min(f._timestamp for f in frames if f.get_type() == "STATUSTEXT" and "no offboard signal" in f.text
                   and f._timestamp > last_setpoint)
    hold_after_s = failsafe - last_setpoint
    assert hold_after_s <= COM_OF_LOSS_T_S + 0.25, hold_after_s
    # its neighbours noticed through liveliness within one second
    noticed_s = []
    for j in (1, 2, 3):
        gone = [t for t in log_times(out / "logs" / f"agent-{j}.log", r"neighbour 4 gone \(liveliness\)") if t >= killed - 0.01]
        assert gone and gone[0] - killed <= 1.0, (j, gone, killed)
        noticed_s.append(gone[0] - killed)
    # the restarted companion joined the fleet in flight and flew the law to the end
    rejoined = (out / "logs" / "agent-4.restart1.log").read_text()
    assert "joining the fleet in flight" in rejoined
    assert "run over after" in rejoined
    joined_s = log_times(out / "logs" / "agent-4.restart1.log", "joining the fleet in flight")[0] - killed
    run = run_json(out)
    assert run["outcome"] == "completed" and run["agent_restarts"] == {"4": 1}
    _assert_run_data_kept(out, 4)
    print(f"FIGURES kill: Hold {hold_after_s:.3f} s after the last setpoint; neighbours noticed after "
          f"{', '.join(f'{x:.3f}' for x in noticed_s)} s; re-joined {joined_s:.1f} s after the kill; "
          f"seeking {result['seeking_time_s']} s")


def test_that_external_px4_vehicles_are_flown_at_their_urls_over_a_lossy_jittery_link(tmp_path):
    scenario = load_scenario(SMALL)
    # given PX4-profile vehicles started outside the fleet, booted 3 m west of their agents' start
    # points, whose every MAVLink datagram, either way, crosses a relay that drops 10 % and delays
    # the rest by 0-20 ms (so some arrive out of order)
    origins = [(float(n), float(e) - 3.0) for n, e in build.start_positions(scenario)]
    out = tmp_path / "run"
    with reserve_udp_block(4) as relay_block:
        relay_base = relay_block.base
    with ExternalStubs(origins, tmp_path / "stubs.log", send_to_base=relay_base) as stubs:
        companion_ports = [int(u.rsplit(":", 1)[1]) for u in stubs.urls]
        with LossyRelay([relay_base + i for i in range(4)], companion_ports, loss=0.10, jitter_s=0.020, seed=1) as relay:
            # when `up --vehicles external` flies them (their URLs and origins in fleet.vehicles)
            done = up(SMALL, out, "realtime", "--vehicles", "external",
                      "--set", f"fleet.vehicles.urls=[{', '.join(stubs.urls)}]",
                      "--set", f"fleet.vehicles.origins_m=[{', '.join(f'[{n}, {e}]' for n, e in origins)}]")
            counts = relay.counts
    # then it still reaches the source, close to the simulator's time, having flown 3 m east first:
    # early by up to 10 % (a vehicle whose setpoint is lost flies on the last one, as PX4 does, so
    # the lossy fleet keeps speed the law meant to shed: runs here came in 4.5-5.1 % early), late by
    # no more than SCENARIOS.md's realtime tolerance; the lockstep tests hold the simulator to 1 %
    assert done.returncode == 0, done.stderr[-3000:]
    result = result_of(out)
    sim = sim_result(SMALL)
    assert result["reached"] and result["collisions"] == [], result
    t_sim, tau = sim["seeking_time_s"], worst_neighbour_age_s(out, 4)
    assert -0.10 * t_sim <= result["seeking_time_s"] - t_sim <= (0.01 + 0.6 * tau) * t_sim, (result["seeking_time_s"], t_sim, tau)
    for o, (lead, whole) in zip(result["obstacles"], sim["obstacles"], strict=True):
        assert abs(o["leader_min_edge_distance_m"] - lead) <= 0.5 and abs(o["fleet_min_edge_distance_m"] - whole) <= 0.5, o
    lost = counts.dropped / (counts.dropped + counts.forwarded)
    assert 0.08 <= lost <= 0.12, counts
    # and every companion landed its vehicle (a mode request retried after a newer one once flew a
    # vehicle back from LAND to HOLD over this link, and its companion waited 60 s in vain)
    exits = {p["name"]: p["exit_code"] for p in run_json(out)["processes"]}
    assert exits == {"world": 0} | {f"agent-{i}": 0 for i in range(1, 5)}, exits
    # and no stub was the fleet's: the result is the companions' telemetry, each kept the link's tlog
    assert result["measured_from"] == "companion telemetry (states.csv)"
    tlogs = sorted((out / "tlogs").glob("agent-*.tlog"))
    assert len(tlogs) == 4
    assert all(len(tlog_frames(t, "SET_POSITION_TARGET_LOCAL_NED")) >= result["ticks"] for t in tlogs)
    _assert_run_data_kept(out, 4)
    print(f"FIGURES lossy: {counts.dropped} of {counts.dropped + counts.forwarded} datagrams dropped ({lost:.1%}); "
          f"seeking {result['seeking_time_s']} s vs sim {sim['seeking_time_s']} s")


class Router:
    """`mass-fleet router` as its own process on a fixed (free) endpoint, so it can be restarted there."""

    def __init__(self, endpoint: str, log: Path) -> None:
        self.endpoint, self.log = endpoint, log
        self.proc: subprocess.Popen[str] | None = None

    def start(self) -> None:
        self.proc = subprocess.Popen([sys.executable, "-m", "mass_fleet", "router", "--listen", self.endpoint],
                                     stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, start_new_session=True)
        assert self.proc.stderr is not None
        line = self.proc.stderr.readline()  # "router listening on ..." once the session is open
        assert "listening" in line, line

    def kill(self) -> None:
        assert self.proc is not None
        self.proc.kill()
        self.proc.wait(10)

    def stop(self) -> None:
        if self.proc is not None:
            stop_process(self.proc)


@pytest.mark.background  # a realtime flight: tests/background_tests.py
def test_that_agents_reconnect_after_a_zenoh_router_restart(tmp_path):
    router = Router(free_tcp_endpoint(), tmp_path / "router.log")
    router.start()
    out = tmp_path / "run"
    seen: dict[str, float] = {}

    def restart_router(out: Path) -> None:
        with FleetWatch(out) as watch:
            watch.wait_sim_time(5.0)
            router.kill()
            seen["killed"] = time.time()
            router.start()
            seen["restarted"] = time.time()
            seq = {i: r.state.seq for i, r in watch.endpoint.snapshot().items()}
            ok = watch.endpoint.wait(lambda w: all((r := w.snapshot().get(i)) is not None and r.state.seq > s
                                                   for i, s in seq.items()), 30)
            seen["all_back"] = time.time() if ok else float("nan")

    try:
        # given a fleet connected through an outside router that is killed and restarted 5 s after release
        done = up(SMALL, out, "realtime", "--zenoh-router", router.endpoint, on_start=restart_router)
    finally:
        router.stop()
    # then every agent's state came back through the new router, and the fleet reached the source
    assert done.returncode == 0, done.stderr[-3000:]
    back_s = seen["all_back"] - seen["restarted"]
    assert back_s <= 10.0, seen
    result = result_of(out)
    assert result["reached"] and result["collisions"] == [], result
    for j in range(1, 5):  # each companion saw its neighbours go and come back
        log = (out / "logs" / f"agent-{j}.log").read_text()
        assert "gone (liveliness)" in log and log.count(" alive") >= 2, log[-1500:]
    _assert_run_data_kept(out, 4)
    print(f"FIGURES router: outage {seen['restarted'] - seen['killed']:.2f} s, all states back {back_s:.2f} s "
          f"after the restart; seeking {result['seeking_time_s']} s")


@pytest.mark.background  # a realtime flight: tests/background_tests.py
def test_that_losing_the_leader_for_good_ends_the_run_at_once_with_a_result(tmp_path):
    out = tmp_path / "run"
    seen: dict[str, float] = {}
    # given a fleet whose leader's companion is killed 2 s after release, with no restarts allowed
    done = up(SMALL, out, "realtime", on_start=kill_at(2.0, "agent-1", seen, group=False))
    # then the run fails there, naming the leader (the capture is agent 1's: the rest flying on to
    # the duration would be for nothing), and keeps its data
    assert done.returncode == 1
    assert "agent-1 exited with code -9 in flight and was not restarted" in done.stderr, done.stderr[-2000:]
    result = result_of(out)
    assert result["outcome"] == "failed" and result["failed_process"] == "agent-1", result
    assert not result["reached"]
    assert result["duration_s"] <= 10.0, result
    _assert_run_data_kept(out, 4)
    print(f"FIGURES leader lost: run ended after {result['duration_s']} s of flight")


@pytest.mark.background  # a realtime flight: tests/background_tests.py
def test_that_a_vehicle_simulator_crash_is_reported_and_the_run_ends_with_a_result(tmp_path):
    out = tmp_path / "run"
    seen: dict[str, float] = {}
    crash_vehicles = kill_at(5.0, "sim-vehicles", seen, group=True)
    # given a fleet whose vehicle simulator is killed (SIGKILL) 5 s after release
    done = up(SMALL, out, "realtime", *LONGER, on_start=crash_vehicles)
    # then the run fails, says what happened and what the companions reported, and keeps its data
    assert done.returncode == 1
    assert "sim-vehicles exited with code -9 during the run" in done.stderr, done.stderr[-2000:]
    result = result_of(out)
    assert result["outcome"] == "failed" and result["failed_process"] == "sim-vehicles", result
    assert not result["reached"]
    reports = result["agent_reports"]
    assert set(reports) == {"1", "2", "3", "4"}, result
    assert all("vehicle lost: no HEARTBEAT" in text for text in reports.values()), reports
    assert 4.0 <= result["duration_s"] <= 7.0, result  # the truth up to the crash is in the result
    _assert_run_data_kept(out, 4)
    world = (out / "world.json").read_text()
    assert "stopped (SIGTERM)" in world
    print(f"FIGURES crash: result covers {result['duration_s']} s of flight; reports {reports}")
