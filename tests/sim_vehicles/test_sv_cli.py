"""`sim-vehicles` as a process: startup lines, MAVProxy attaches, SIGTERM is clean, logs are readable."""

from __future__ import annotations

import csv
import os
import random
import socket
import subprocess
import sys
import threading
from pathlib import Path

import pytest
from mass_fleet.free_ports import BELOW_EPHEMERAL
from sv_helpers import Control, MavClient, StubProcess, free_udp_port

pytestmark = pytest.mark.slow


def _free_base(count: int) -> tuple[int, socket.socket, int]:
    """A base port whose vehicle-5 port we can bind (the others only need not collide), below the
    ephemeral range (mass_fleet/free_ports.py)."""
    low, high = BELOW_EPHEMERAL
    for _ in range(50):
        base = random.randint(low, high - count)
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            s.bind(("127.0.0.1", base + 5))
        except OSError:
            s.close()
            continue
        return base, s, base + 5
    raise RuntimeError("no free port")


def test_that_mavproxy_attaches_to_vehicle_5_of_7_and_fetches_the_parameter_list(tmp_path: Path) -> None:
    base, probe, port = _free_base(7)
    probe.close()
    stub = StubProcess("--count", "7", "--api-port", str(base), "--api-bind-port", "0", "--gcs-port", "0")
    mavproxy = os.path.join(os.path.dirname(sys.executable), "mavproxy.py")
    proc = subprocess.Popen([sys.executable, mavproxy, f"--master=udpin:127.0.0.1:{port}", "--non-interactive",
                             f"--state-basedir={tmp_path}", "--cmd=param show MIS_TAKEOFF_ALT"],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=tmp_path)
    lines: list[str] = []
    done = threading.Event()

    def pump() -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            lines.append(line.strip())
            if line.startswith("Saved ") and "parameters to" in line:
                done.set()

    threading.Thread(target=pump, daemon=True).start()
    try:
        assert done.wait(40), lines[-20:]
    finally:
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
        rc = stub.stop()
    assert rc == 0
    assert len([x for x in stub.lines if x.startswith("vehicle ")]) == 7
    assert "vehicle 5 sysid=6 api=127.0.0.1:" in next(x for x in stub.lines if x.startswith("vehicle 5 "))
    assert any("Detected vehicle 6:1" in x for x in lines), lines
    received = next(x for x in lines if x.startswith("Received "))
    assert received.split()[1] == "27"  # the whole PX4 table (params.px4_specs)
    saved = next(x for x in lines if x.startswith("Saved "))
    parm = Path(saved.split(" to ", 1)[1]).read_text()
    values = {row.split()[0]: float(row.split()[1]) for row in parm.splitlines() if row.strip()}
    assert values["MIS_TAKEOFF_ALT"] == 2.5
    assert values["MAV_SYS_ID"] == 6  # INT32 sent bytewise like PX4, decoded by MAVProxy


def test_that_sigterm_stops_cleanly_and_flushes_truth_and_tlogs(tmp_path: Path) -> None:
    client = MavClient(sysid=1, compid=191)
    truth = tmp_path / "truth.csv"
    stub = StubProcess("--count", "2", "--api-port", str(client.port), "--api-bind-port", "0", "--gcs-port", "0",
                       "--clock", "external", "--truth-log", str(truth), "--tlog", str(tmp_path / "tlogs"),
                       "--start", "0,0", "--start", "10,-5")
    ctl = Control(stub.control_port())
    try:
        client.wait("HEARTBEAT")
        for _ in range(25):
            assert ctl.step(10_000)["ok"]
        client.send(client.mav.ping_encode(1, 7, 0, 0))
        assert client.wait("PING", lambda m: m.seq == 7).target_system == 1
        ctl.step(10_000)
        state = ctl.call("state")
        assert state["vehicles"]["2"]["n"] == 0.0 and state["time_us"] == 260_000
    finally:
        ctl.close()
        rc = stub.stop()
        client.close()
    assert rc == 0
    assert any("stopped at t=0.260" in x for x in stub.stderr), stub.stderr[-5:]
    rows = list(csv.DictReader(truth.open()))
    assert len(rows) == 2 * 3 * 26  # 26 steps of 10 ms = sub-steps 4+4+2 ms, 2 vehicles
    assert rows[-1]["t_s"] == "0.260000" and rows[-1]["sysid"] == "2"
    dump = subprocess.run([sys.executable, os.path.join(os.path.dirname(sys.executable), "mavlogdump.py"),
                           "--types", "HEARTBEAT,PING", str(tmp_path / "tlogs" / "vehicle-1.api.tlog")],
                          capture_output=True, text=True, timeout=60)
    assert dump.returncode == 0, dump.stderr
    assert "HEARTBEAT" in dump.stdout
    assert dump.stdout.count("PING") >= 2  # request in, reply out (+ the 1 Hz PING stream)


def test_that_bad_arguments_exit_with_an_error() -> None:
    exe = os.path.join(os.path.dirname(sys.executable), "sim-vehicles")
    res = subprocess.run([exe, "--count", "2", "--start", "1,2"], capture_output=True, text=True, timeout=30)
    assert res.returncode == 2 and "--start" in res.stderr


def test_that_a_ground_station_gets_every_vehicles_gcs_link_with_its_own_sequence(tmp_path: Path) -> None:
    import time

    from pymavlink.dialects.v20 import common as mavlink

    # given a ground station listening where --gcs-host/--gcs-port send (what `up --gcs` passes)
    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs.bind(("127.0.0.1", 0))
    gcs.settimeout(0.2)
    stub = StubProcess("--count", "3", "--api-bind-port", "0", "--api-port", str(free_udp_port()),
                       "--gcs-host", "127.0.0.1", "--gcs-port", str(gcs.getsockname()[1]), "--gcs-bind-port", "0")
    codec = mavlink.MAVLink(None)
    codec.robust_parsing = True
    seqs: dict[tuple[int, int], list[int]] = {}
    try:
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline and (len(seqs) < 3 or min(len(v) for v in seqs.values()) < 50):
            try:
                data, addr = gcs.recvfrom(65535)
            except OSError:
                continue
            for msg in codec.parse_buffer(data) or []:
                if msg.get_type() != "BAD_DATA":
                    seqs.setdefault((msg.get_srcSystem(), addr[1]), []).append(msg.get_seq())
    finally:
        stub.stop()
        gcs.close()
    # then each vehicle has a link of its own, and no frame of it is missing from its sequence
    assert sorted(sysid for sysid, _ in seqs) == [1, 2, 3], sorted(seqs)
    assert all(all((b - a) % 256 == 1 for a, b in zip(s, s[1:])) for s in seqs.values())
