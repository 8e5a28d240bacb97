"""The whole fleet as processes: `mass-fleet up` against `mass-fleet sim` (SCENARIOS.md tolerances).

Each test runs `mass-fleet up` as a subprocess (router, vehicles, world, one companion per agent,
all on 127.0.0.1 free ports) and compares its result.json with the in-process simulator's.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from helpers import REPO, SCENARIOS
from mass_fleet.config import load_scenario
from mass_fleet.sim.simulator import simulate

pytestmark = pytest.mark.slow

CANONICAL = ["static_mapf", "static_vapf", "shrink_mapf", "shrink_vapf", "shrink_move_mapf", "shrink_move_vapf"]
UP_TIMEOUT_S = 600


def up(scenario: Path, out: Path, clock: str, *extra: str, on_start=None) -> subprocess.CompletedProcess[str]:
    proc = subprocess.Popen([sys.executable, "-m", "mass_fleet", "up", str(scenario), "--clock", clock, "--out", str(out), *extra],
                            cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    watcher = None
    if on_start is not None:
        watcher = threading.Thread(target=on_start, args=(out,), daemon=True)
        watcher.start()
    try:
        stdout, stderr = proc.communicate(timeout=UP_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        proc.terminate()
        stdout, stderr = proc.communicate(timeout=30)
        pytest.fail(f"mass-fleet up did not finish in {UP_TIMEOUT_S} s:\n{stdout[-2000:]}\n{stderr[-2000:]}")
    if watcher is not None:
        watcher.join(30)
    return subprocess.CompletedProcess(proc.args, proc.returncode, stdout, stderr)


def sim_result(name: str) -> dict:
    f = simulate(load_scenario(SCENARIOS / f"{name}.yaml")).figures[0]
    return {
        "reached": f.reached, "seeking_time_s": f.seeking_time_s, "min_scale": f.min_scale,
        "first_shrink_t_s": f.first_shrink_t_s, "collisions": f.collisions,
        "formation_final": f.formation_rms_final_m,
        "obstacles": [(o.leader_min_edge_distance_m, o.fleet_min_edge_distance_m) for o in f.obstacles],
    }


def assert_within_fleet_tolerance(fleet: dict, sim: dict, moving: bool) -> None:
    """SCENARIOS.md, 'Lockstep, and realtime with neighbour propagation'."""
    assert fleet["reached"] == sim["reached"]
    assert fleet["collisions"] == [] or sim["collisions"]
    assert fleet["min_scale"] == pytest.approx(sim["min_scale"], abs=1e-9)
    assert abs(fleet["seeking_time_s"] - sim["seeking_time_s"]) <= 0.01 * sim["seeking_time_s"]
    for k, (o, (lead, whole)) in enumerate(zip(fleet["obstacles"], sim["obstacles"], strict=True)):
        leader_tol = 0.15 if (moving and k == 2) else 0.10
        assert abs(o["leader_min_edge_distance_m"] - lead) <= leader_tol, o
        assert abs(o["fleet_min_edge_distance_m"] - whole) <= 0.15, o
    assert abs(fleet["formation_rms_error_m"]["final"] - sim["formation_final"]) <= 0.05
    if sim["first_shrink_t_s"] is None:
        assert fleet["first_shrink_t_s"] is None
    else:
        assert abs(fleet["first_shrink_t_s"] - sim["first_shrink_t_s"]) <= 0.3


def setpoints_in_tlog(path: Path) -> int:
    from pymavlink import mavutil

    log = mavutil.mavlink_connection(str(path))
    count = 0
    while (msg := log.recv_match(type="SET_POSITION_TARGET_LOCAL_NED")) is not None:
        count += msg.get_srcComponent() == 191
    return count


class OutsideObserver:
    """Joins the fleet's router from outside: counts agent states, injects garbage on a fleet key."""

    def __init__(self) -> None:
        self.states: dict[int, int] = {}
        self.garbage_sent = 0
        self.error: str | None = None

    def __call__(self, out: Path) -> None:
        import time

        from mass_fleet.comms.keys import FleetKeys
        from mass_fleet.comms.zenoh_bus import ZenohBus
        from mass_fleet.comms.zenoh_config import client_endpoint

        deadline = time.monotonic() + 120
        run = None
        while time.monotonic() < deadline:  # run.json appears with the endpoint once the router is up
            try:
                run = json.loads((out / "run.json").read_text())
                if run.get("zenoh_endpoint"):
                    break
            except (OSError, ValueError):
                pass
            threading.Event().wait(0.2)
        if run is None:
            self.error = "no run.json"
            return
        with ZenohBus.open(client_endpoint(run["zenoh_endpoint"])) as bus:
            watch = bus.supervisor_endpoint(run["fleet"])
            key = FleetKeys(run["fleet"]).state(2)
            ok = watch.wait(lambda w: len(w.snapshot()) == 7, 300)
            if not ok:
                self.error = "never saw all 7 agents' states"
                return
            for payload in (b"", b"garbage", b"MF\x09\x01" + bytes(88), b"MF\x01\x01" + bytes(10), bytes(5000)):
                for _ in range(20):
                    bus.put(key, payload)
                    self.garbage_sent += 1
            self.states = {i: r.state.seq for i, r in watch.snapshot().items()}


@pytest.mark.parametrize("name", CANONICAL)
def test_that_lockstep_up_gives_the_simulators_figures(tmp_path, name):
    observer = OutsideObserver() if name == "static_mapf" else None
    done = up(SCENARIOS / f"{name}.yaml", tmp_path / "run", "lockstep", on_start=observer)
    out = tmp_path / "run"
    assert done.returncode == 0, done.stderr[-3000:]
    result = json.loads((out / "result.json").read_text())
    assert result["schema"] == "mass-fleet/result/1" and result["mode"] == "lockstep"
    assert_within_fleet_tolerance(result, sim_result(name), moving="move" in name)
    assert result["late_setpoints"] == {}
    # the setpoints really travelled over MAVLink: one per tick from each companion, in its tlog
    tlogs = sorted((out / "tlogs").glob("*.tlog"))
    assert len(tlogs) == 7
    assert all(setpoints_in_tlog(t) >= result["ticks"] for t in tlogs)
    run = json.loads((out / "run.json").read_text())
    assert run["outcome"] == "completed"
    assert {p["role"] for p in run["processes"]} >= {"agent", "world", "sim-vehicles"}
    assert all(p["exit_code"] == 0 for p in run["processes"] if p["role"] in ("agent", "world"))
    if observer is not None:
        # the neighbour data really travelled over Zenoh: an outside subscriber saw every agent's state
        assert observer.error is None, observer.error
        assert set(observer.states) == set(range(1, 8))
        # and the garbage it published on agent 2's key was counted and dropped by agent 2's neighbours
        # (each kind arrived and was counted under its reason; the figures above are unaffected)
        log = (out / "logs" / "agent-1.log").read_text()
        counters = re.search(r"bus counters (\{.*\})", log)
        assert counters is not None, log[-2000:]
        dropped = eval(counters.group(1))  # noqa: S307 - our own log line, a dict literal
        assert {"bad_magic", "bad_version", "wrong_length"} <= {k for k, v in dropped.items() if v > 0}, dropped
        assert sum(v for k, v in dropped.items() if k not in ("accepted", "stale")) <= observer.garbage_sent


def test_that_lockstep_runs_are_deterministic(tmp_path):
    args = ("--set", "run.duration_s=3")
    for run in ("a", "b"):
        assert up(SCENARIOS / "shrink_move_vapf.yaml", tmp_path / run, "lockstep", *args).returncode == 0
    assert (tmp_path / "a" / "result.json").read_bytes() == (tmp_path / "b" / "result.json").read_bytes()
    assert (tmp_path / "a" / "trajectory.csv").read_bytes() == (tmp_path / "b" / "trajectory.csv").read_bytes()


def test_that_realtime_up_reaches_the_source_within_the_realtime_tolerance(tmp_path):
    done = up(SCENARIOS / "static.yaml", tmp_path / "run", "realtime")
    assert done.returncode == 0, done.stderr[-3000:]
    result = json.loads((tmp_path / "run" / "result.json").read_text())
    assert result["mode"] == "realtime"
    sim = sim_result("static_mapf")
    assert result["reached"] and result["collisions"] == []
    # SCENARIOS.md's realtime tolerance, with tau the worst neighbour-data age the companions used
    # (on a loaded 2-core machine some control ticks are missed; propagation removes the rest)
    ages = [float(m) for log in (tmp_path / "run" / "logs").glob("agent-*.log")
            for m in re.findall(r"worst neighbour age ([\d.]+) s", log.read_text())]
    assert len(ages) == 7
    tau = max(ages)
    t_sim = sim["seeking_time_s"]
    assert -0.01 * t_sim <= result["seeking_time_s"] - t_sim <= (0.01 + 0.6 * tau) * t_sim
    for o, (lead, whole) in zip(result["obstacles"], sim["obstacles"], strict=True):
        assert abs(o["leader_min_edge_distance_m"] - lead) <= 0.10 + 4.0 * tau
        assert abs(o["fleet_min_edge_distance_m"] - whole) <= 0.15 + 4.0 * tau
