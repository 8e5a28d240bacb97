"""Running `mass-fleet up` from a test, and SCENARIOS.md's fleet-vs-simulator tolerances."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from helpers import REPO, SCENARIOS
from mass_fleet.config import load_scenario
from mass_fleet.launch.priority import pass_on_niceness
from mass_fleet.sim.simulator import simulate

UP_TIMEOUT_S = 600

_flying: set[subprocess.Popen[str]] = set()
_flying_lock = threading.Lock()
_session_over = False


def stop_all() -> None:
    """End every `up` still running (``up`` stops its fleet on SIGTERM) and start no more: the
    session's teardown, for runs in background threads (background_tests.py, background_fleets.py)."""
    global _session_over
    with _flying_lock:
        _session_over = True
        for proc in _flying:
            if proc.poll() is None:
                proc.terminate()


def up(scenario: Path, out: Path, clock: str, *extra: str, on_start=None, nice: int = 0,
       on_process=None, env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    """Run `mass-fleet up` to its end, in a session of its own (the kernel's unit of CPU share, so
    that a busy test process beside it takes none of its share); ``on_start(out)`` in a thread
    beside it, ``nice`` its CPU niceness (its processes inherit it), ``on_process(popen)`` told the
    process once started, ``env`` added to its environment."""
    command = [sys.executable, "-m", "mass_fleet", "up", str(scenario), "--clock", clock, "--out", str(out), *extra]
    if nice:
        command = [shutil.which("nice") or "nice", "-n", str(nice), *command]
    with _flying_lock:
        if _session_over:
            pytest.fail("the test session is ending: no more fleets")
        proc = subprocess.Popen(command, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                env={**os.environ, **(env or {})}, start_new_session=True)
        _flying.add(proc)
    if nice:  # a session of its own is a CPU share of its own (autogroup), at nice 0 unless given this
        pass_on_niceness(proc.pid, nice)
    if on_process is not None:
        on_process(proc)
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
    finally:
        with _flying_lock:
            _flying.discard(proc)
    if watcher is not None:
        watcher.join(30)
    return subprocess.CompletedProcess(proc.args, proc.returncode, stdout, stderr)


def sim_result(name: str | Path, overrides: tuple[str, ...] = ()) -> dict:
    """The in-process simulator's figures for a canonical scenario name or a scenario file."""
    path = name if isinstance(name, Path) else SCENARIOS / f"{name}.yaml"
    f = simulate(load_scenario(path, overrides)).figures[0]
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


def worst_neighbour_age_s(out: Path, agents: int) -> float:
    """SCENARIOS.md's tau: the oldest neighbour sample any companion's law used (from their logs)."""
    ages = [float(m) for log in (out / "logs").glob("agent-*.log")
            for m in re.findall(r"worst neighbour age ([\d.]+) s", log.read_text())]
    assert len(ages) >= agents, f"{len(ages)} companions reported their neighbour age, expected {agents}"
    return max(ages)


def missed_tick_fractions(out: Path, agents: int) -> dict[str, float]:
    """Each companion's missed control deadlines as a fraction of its ticks (from its log's last line)."""
    fractions = {}
    for log in sorted((out / "logs").glob("agent-*.log")):
        for flown, missed in re.findall(r"run over after (\d+) ticks \(\d+ with missing neighbours, (\d+) missed", log.read_text()):
            fractions[log.stem] = int(missed) / max(1, int(flown) + int(missed))
    assert len(fractions) >= agents, f"{len(fractions)} companions reported their ticks, expected {agents}"
    return fractions


def assert_within_realtime_tolerance(result: dict, sim: dict, tau: float) -> None:
    """SCENARIOS.md, 'Realtime without propagation' with tau the worst neighbour-data age used."""
    assert result["reached"], {k: result.get(k) for k in ("end_reason", "duration_s", "notes", "outcome", "error")}
    assert result["collisions"] == []
    t_sim = sim["seeking_time_s"]
    assert -0.01 * t_sim <= result["seeking_time_s"] - t_sim <= (0.01 + 0.6 * tau) * t_sim, (result["seeking_time_s"], t_sim, tau)
    for o, (lead, whole) in zip(result["obstacles"], sim["obstacles"], strict=True):
        assert abs(o["leader_min_edge_distance_m"] - lead) <= 0.10 + 4.0 * tau, (o, lead, tau)
        assert abs(o["fleet_min_edge_distance_m"] - whole) <= 0.15 + 4.0 * tau, (o, whole, tau)


def result_of(out: Path) -> dict:
    return json.loads((out / "result.json").read_text())


def run_json(out: Path) -> dict:
    return json.loads((out / "run.json").read_text())


def stall_vehicles_near_capture(scenario: Path, margin_m: float, stall_s: float, seen: dict[str, float]):
    """An ``up`` watcher that freezes sim-vehicles (SIGSTOP, then SIGCONT) for ``stall_s`` once the
    leader reports itself within ``margin_m`` of the capture radius, as a loaded machine starves it;
    the wall time of the stall goes to ``seen["stalled"]``."""
    import math
    import os
    import signal
    import time

    from mass_fleet.config import build

    s = load_scenario(scenario)
    field, radius = build.source_field(s), s.run.capture_radius_m

    def near(endpoint) -> bool:
        r = endpoint.snapshot().get(1)
        return r is not None and math.dist(r.state.pos_m, field.centre(r.state.t_s)) <= radius + margin_m

    def act(out: Path) -> None:
        with FleetWatch(out) as watch:
            if not watch.endpoint.wait(near, 300):
                return
            pid = watch.process("sim-vehicles")["pid"]
            os.kill(pid, signal.SIGSTOP)
            seen["stalled"] = time.time()
            threading.Event().wait(stall_s)  # the stall's length, not a wait for anything
            os.kill(pid, signal.SIGCONT)
    return act


class FleetWatch:
    """An outside client of a running fleet's router, found through its run.json (a test's eyes)."""

    def __init__(self, out: Path, timeout_s: float = 120.0) -> None:
        import time

        deadline = time.monotonic() + timeout_s
        self.run: dict = {}
        while time.monotonic() < deadline:  # run.json appears with the endpoint once the router is up
            try:
                self.run = run_json(out)
                if self.run.get("zenoh_endpoint"):
                    break
            except (OSError, ValueError):
                pass
            threading.Event().wait(0.1)
        else:
            raise AssertionError(f"no run.json with a zenoh endpoint in {out} after {timeout_s} s")
        self.out = out

    def __enter__(self) -> FleetWatch:
        from mass_fleet.comms.zenoh_bus import ZenohBus
        from mass_fleet.comms.zenoh_config import client_endpoint

        self.bus = ZenohBus.open(client_endpoint(self.run["zenoh_endpoint"]))
        self.endpoint = self.bus.supervisor_endpoint(self.run["fleet"])
        return self

    def __exit__(self, *exc: object) -> None:
        self.endpoint.close()
        self.bus.close()

    def wait_sim_time(self, t_s: float, timeout_s: float = 180.0) -> None:
        """Until the leader has flown ``t_s`` seconds since release."""
        ok = self.endpoint.wait(lambda w: (r := w.snapshot().get(1)) is not None and r.state.t_s >= t_s, timeout_s)
        assert ok, f"the leader did not reach t = {t_s} s within {timeout_s} s"

    def process(self, name: str) -> dict:
        """run.json's record of child ``name`` (re-read: restarts add children)."""
        for p in run_json(self.out)["processes"]:
            if p["name"] == name:
                return p
        raise AssertionError(f"no process {name} in run.json")


def tlog_frames(path: Path, *types: str) -> list:
    """Every frame of ``types`` in a .tlog, each with its ``_timestamp`` (wall seconds)."""
    from pymavlink import mavutil

    log = mavutil.mavlink_connection(str(path))
    frames = []
    while (msg := log.recv_match(type=list(types))) is not None:
        frames.append(msg)
    return frames


def log_times(path: Path, pattern: str) -> list[float]:
    """Wall times (seconds since the epoch) of the log lines matching ``pattern`` (logs stamp HH:MM:SS.mmm)."""
    import datetime as dt
    import time

    day = dt.datetime.fromtimestamp(path.stat().st_mtime).date()
    out = []
    for line in path.read_text().splitlines():
        if re.search(pattern, line) and re.match(r"\d\d:\d\d:\d\d\.\d{3} ", line):
            clock = dt.datetime.strptime(line[:12], "%H:%M:%S.%f").time()
            out.append(time.mktime(dt.datetime.combine(day, clock).timetuple()) + clock.microsecond / 1e6)
    return out


class GroundStation:
    """What QGroundControl does with a fleet's GCS links: listen on a UDP port, tell vehicles apart
    by sysid, and count the frames each link lost from the gaps in its sequence numbers."""

    def __init__(self, ask_positions: bool = False) -> None:
        """``ask_positions``: ask each new vehicle for LOCAL_POSITION_NED at 5 Hz, as a ground station
        asks an ArduPilot (which streams nothing unasked) for its telemetry."""
        import socket

        from pymavlink.dialects.v20 import common as mavlink

        self.ask_positions = ask_positions
        self.positions: dict[int, list[tuple[float, float, float, int]]] = {}
        """sysid -> (wall time, vn, ve, custom_mode at the time) of each LOCAL_POSITION_NED."""
        self._modes: dict[int, int] = {}
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 * 1024 * 1024)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.2)
        self.url = f"udpout://127.0.0.1:{self.sock.getsockname()[1]}"
        self.mav = mavlink.MAVLink(None)
        self.mav.robust_parsing = True
        self.heartbeats: dict[int, int] = {}
        self.frames: dict[tuple[int, int], int] = {}
        self.lost: dict[tuple[int, int], int] = {}
        self._last_seq: dict[tuple[int, int], int] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._listen, daemon=True)

    def __enter__(self) -> "GroundStation":
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(5)
        self.sock.close()

    def _listen(self) -> None:
        import time

        from pymavlink.dialects.v20 import common as mavlink

        while not self._stop.is_set():
            try:
                data, addr = self.sock.recvfrom(65535)
            except OSError:
                continue
            for msg in self.mav.parse_buffer(data) or []:
                if msg.get_type() == "BAD_DATA":
                    continue
                link = (msg.get_srcSystem(), addr[1])
                if link not in self.frames and self.ask_positions:
                    ask = mavlink.MAVLink_command_long_message(msg.get_srcSystem(), 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                                                               0, 32, 200_000, 0, 0, 0, 0, 0)
                    self.sock.sendto(ask.pack(mavlink.MAVLink(None, srcSystem=255, srcComponent=190)), addr)
                self.frames[link] = self.frames.get(link, 0) + 1
                if link in self._last_seq:
                    self.lost[link] = self.lost.get(link, 0) + (msg.get_seq() - self._last_seq[link] - 1) % 256
                self._last_seq[link] = msg.get_seq()
                if msg.get_type() == "HEARTBEAT" and msg.get_srcComponent() == 1:  # the autopilot's, not a
                    # companion's that an ArduPilot routes to its other links
                    self.heartbeats[msg.get_srcSystem()] = self.heartbeats.get(msg.get_srcSystem(), 0) + 1
                    self._modes[msg.get_srcSystem()] = msg.custom_mode
                elif msg.get_type() == "LOCAL_POSITION_NED":
                    self.positions.setdefault(msg.get_srcSystem(), []).append(
                        (time.time(), msg.vx, msg.vy, self._modes.get(msg.get_srcSystem(), -1)))
