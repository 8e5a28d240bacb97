"""The whole fleet as processes: `mass-fleet up` against `mass-fleet sim` (SCENARIOS.md tolerances).

Each test runs `mass-fleet up` as a subprocess (router, vehicles, world, one companion per agent,
all on 127.0.0.1 free ports) and compares its result.json with the in-process simulator's.
"""

from __future__ import annotations

import json
import re
import threading
from pathlib import Path

import pytest

from background_fleets import BackgroundFleets
from fleet_checks import (assert_within_fleet_tolerance, assert_within_realtime_tolerance, setpoints_in_tlog, sim_result,
                          stall_vehicles_near_capture, up, worst_neighbour_age_s)
from helpers import SCENARIOS
from run_files import assert_mcap_matches_the_run, assert_wide_csv_matches_the_run

from mass_fleet.config.loader import load_scenario

pytestmark = pytest.mark.slow

CANONICAL = ["static_mapf", "static_vapf", "shrink_mapf", "shrink_vapf", "shrink_move_mapf", "shrink_move_vapf"]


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

        deadline = time.monotonic() + 600  # the run is a background one (at nice 19): its waits are long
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
        garbage = (b"", b"garbage", b"MF\x09\x01" + bytes(88), b"MF\x01\x01" + bytes(10), bytes(5000))
        forwarded = threading.Semaphore(0)
        with ZenohBus.open(client_endpoint(run["zenoh_endpoint"])) as bus, \
                ZenohBus.open(client_endpoint(run["zenoh_endpoint"])) as listener:
            watch = bus.supervisor_endpoint(run["fleet"])
            key = FleetKeys(run["fleet"]).state(2)
            # the router's copies of the garbage: the session stays open until all came back (on a
            # loaded machine the tail of this burst once never reached the companions, most likely
            # because the session closed with those puts still queued)
            listener.subscribe(key, lambda _k, payload: forwarded.release() if payload in garbage else None)
            ok = watch.wait(lambda w: len(w.snapshot()) == 7, 900)
            if not ok:
                self.error = "never saw all 7 agents' states"
                return
            for payload in garbage:
                for _ in range(20):
                    bus.put(key, payload)
                    self.garbage_sent += 1
            if not all(forwarded.acquire(timeout=120) for _ in range(self.garbage_sent)):
                self.error = "the router did not forward all the garbage"
            self.states = {i: r.state.seq for i, r in watch.snapshot().items()}


TWO_AT_ONCE = 2
"""Lockstep fleets at once: one 7-agent fleet keeps ~1.6 of the 2 cores busy (the rest is the
conductor waiting for the slowest process), so two overlap their waits; a lockstep run's figures
do not depend on its speed."""
CANONICAL_OBSERVER = OutsideObserver()
"""Watches static_mapf's router from outside (see the test)."""


def canonical_fleets(root: Path) -> BackgroundFleets:
    """The six canonical scenarios through `up --clock lockstep`, two fleets at a time (free ports
    and fleet ids keep them apart); static_mapf with an outside observer on its router. The suite's
    conftest starts them in the background once collection picked a test that needs them."""
    return BackgroundFleets(root, {name: SCENARIOS / f"{name}.yaml" for name in CANONICAL}, TWO_AT_ONCE,
                            on_start={"static_mapf": CANONICAL_OBSERVER})


@pytest.fixture(scope="module")
def canonical_runs(request, tmp_path_factory):
    """The canonical runs, flown in the background since collection (tests/system/conftest.py), or
    here and now when that did not start them."""
    fleets = getattr(request.config, "canonical_fleets", None)
    if fleets is None:
        fleets = canonical_fleets(tmp_path_factory.mktemp("canonical"))
        fleets.start()
        request.addfinalizer(fleets.stop)
    return fleets, CANONICAL_OBSERVER


@pytest.mark.timeout(1200)  # the first one waits for all six runs
@pytest.mark.parametrize("name", CANONICAL)
def test_that_lockstep_up_gives_the_simulators_figures(canonical_runs, name):
    fleets, shared_observer = canonical_runs
    done, out = fleets.result(name, timeout_s=1100)
    observer = shared_observer if name == "static_mapf" else None
    assert done.returncode == 0, done.stderr[-3000:]
    result = json.loads((out / "result.json").read_text())
    assert result["schema"] == "mass-fleet/result/1" and result["mode"] == "lockstep"
    assert_within_fleet_tolerance(result, sim_result(name), moving="move" in name)
    assert result["late_setpoints"] == {}
    # the setpoints really travelled over MAVLink: one per tick from each companion, in its tlog
    tlogs = sorted((out / "tlogs").glob("*.tlog"))
    assert len(tlogs) == 7
    assert all(setpoints_in_tlog(t) >= result["ticks"] for t in tlogs)
    # the wide CSV and the MCAP say what result.json and trajectory.csv say, with every companion's ticks
    assert_wide_csv_matches_the_run(out)
    mcap = assert_mcap_matches_the_run(out, load_scenario(SCENARIOS / f"{name}.yaml").run.capture_radius_m)
    assert all(len(mcap.messages[f"/agent{i}/control"]) == result["ticks"] for i in range(1, 8))
    run = json.loads((out / "run.json").read_text())
    assert run["outcome"] == "completed"
    assert {p["role"] for p in run["processes"]} >= {"agent", "world", "sim-vehicles"}
    assert all(p["exit_code"] == 0 for p in run["processes"] if p["role"] in ("agent", "world"))
    assert all(p["warm"] for p in run["processes"] if p["role"] == "agent")  # forked (launch/warm_start.py)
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
    from concurrent.futures import ThreadPoolExecutor

    # given the same scenario flown twice at the same time (so on a differently loaded machine),
    # once with its companions forked from the warm starter and once exec'd (launch/warm_start.py)
    args = ("--set", "run.duration_s=3")
    warm = {"a": "1", "b": "0"}
    with ThreadPoolExecutor(TWO_AT_ONCE) as pool:
        done = list(pool.map(lambda run: up(SCENARIOS / "shrink_move_vapf.yaml", tmp_path / run, "lockstep", *args,
                                            env={"MASS_FLEET_WARM_START": warm[run]}), ("a", "b")))
    assert [d.returncode for d in done] == [0, 0], [d.stderr[-2000:] for d in done]
    forked = {run: {p["warm"] for p in json.loads((tmp_path / run / "run.json").read_text())["processes"]
                    if p["role"] == "agent"} for run in ("a", "b")}
    assert forked == {"a": {True}, "b": {False}}
    # then both wrote the same bytes
    assert (tmp_path / "a" / "result.json").read_bytes() == (tmp_path / "b" / "result.json").read_bytes()
    for name in ("trajectory.csv", "trajectory_wide.csv", "run.mcap"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes(), name
    # and those files say what the result says (a 3 s run: not reached)
    assert_wide_csv_matches_the_run(tmp_path / "a")
    run = assert_mcap_matches_the_run(tmp_path / "a", load_scenario(SCENARIOS / "shrink_move_vapf.yaml").run.capture_radius_m)
    result = json.loads((tmp_path / "a" / "result.json").read_text())
    assert all(len(run.messages[f"/agent{i}/control"]) == result["ticks"] for i in range(1, 8))


REALTIME_RATE = ("run.control_rate_hz=50", "fleet.altitude_m=4")
"""scenarios/static.yaml at 50 Hz and 4 m. Seven companions at 100 Hz need about 1.4 of this
machine's 2 cores: they missed 800-1 400 of 6 100 ticks, the starved vehicle simulator ran late
on a third of its physics ticks, and the seeking time spread from -1.3 % to +0.4 % about the
simulator's. At 50 Hz they miss none and land within 0.2 %. The law is planar, so 4 m instead of
10 only saves the suite 15 s of climbing and landing in real time."""


@pytest.mark.background  # a realtime flight: tests/background_tests.py
def test_that_realtime_up_reaches_the_source_within_the_realtime_tolerance(tmp_path):
    seen: dict[str, float] = {}
    # the vehicle simulator frozen for 0.3 s just before the capture, as a loaded machine starves
    # it: the leader's reported position runs ahead of the frozen truth, and a world that ended the
    # run there braked the leader short of the radius ("captured", yet not reached; CI saw it)
    stall = stall_vehicles_near_capture(SCENARIOS / "static.yaml", 0.05, 0.3, seen)
    done = up(SCENARIOS / "static.yaml", tmp_path / "run", "realtime", *(a for o in REALTIME_RATE for a in ("--set", o)),
              on_start=stall)
    assert done.returncode == 0, done.stderr[-3000:]
    assert "stalled" in seen
    result = json.loads((tmp_path / "run" / "result.json").read_text())
    assert result["mode"] == "realtime"
    # SCENARIOS.md's realtime tolerance, with tau the worst neighbour-data age the companions used
    # (on a loaded 2-core machine some control ticks are missed; propagation removes the rest)
    assert_within_realtime_tolerance(result, sim_result("static_mapf", REALTIME_RATE), worst_neighbour_age_s(tmp_path / "run", 7))
