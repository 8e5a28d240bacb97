"""`sim-vehicles --signing-key FILE` as a process: it says it signs, refuses a bad file, logs its rejects."""

from __future__ import annotations

import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from mass_fleet.security import FleetSecrets
from security_helpers import MASK_VEL_YAW, WAIT_S, MavClient, free_udp_port
from sv_helpers import Control, StubProcess

pytestmark = pytest.mark.slow


def _wait_state(ctl: Control, predicate: Callable[[dict[str, Any]], bool]) -> dict[str, Any]:
    """Vehicle 1's state once predicate holds (one control round trip per try, no sleep)."""
    deadline = time.monotonic() + WAIT_S
    while not predicate(state := ctl.call("state")["vehicles"]["1"]):
        assert time.monotonic() < deadline, f"not seen within {WAIT_S} s: {state}"
    return state


def test_that_a_signed_stub_process_counts_rejects_in_state_and_in_its_exit_line(fleet_secrets: FleetSecrets) -> None:
    # given `sim-vehicles --signing-key FILE` on the external clock, streaming to an unsigned client
    client = MavClient()
    stub = StubProcess("--count", "1", "--api-port", str(client.port), "--api-bind-port", "0", "--gcs-port", "0",
                       "--clock", "external", "--signing-key", str(fleet_secrets.signing_key_file))
    ctl = Control(stub.control_port())
    try:
        # then its ready line says so
        assert stub.lines[-1] == "ready count=1 autopilot=px4 clock=external physics_hz=250 signing=on"
        # when the client, which has heard the vehicle, sends one unsigned setpoint
        client.wait("HEARTBEAT")
        client.setpoint(MASK_VEL_YAW)
        # then the control channel counts one reject for vehicle 1, and no setpoint
        state = _wait_state(ctl, lambda s: s["signing"]["rejected"] == 1)
        assert state["signing"] == {"enabled": True, "rejected": 1} and state["setpoints"] == 0
    finally:
        ctl.close()
        code = stub.stop()
        client.close()
    # and the exit line (SIGTERM: a clean stop) lists it per sysid
    assert code == 0
    last = [line for line in stub.stderr if "sim-vehicles stopped" in line][-1]
    assert "signing rejects per sysid {1: 1}" in last and "'rx_rejected_unsigned': 1" in last


def test_that_a_bad_key_file_is_refused_with_its_name(tmp_path: Path) -> None:
    # given a key file of the wrong size
    bad = tmp_path / "key.bin"
    bad.write_bytes(b"\x01" * 32)
    # when sim-vehicles is started with it
    proc = subprocess.run([sys.executable, "-m", "sim_vehicles", "--signing-key", str(bad), "--gcs-port", "0",
                           "--api-bind-port", "0", "--api-port", str(free_udp_port())],
                          capture_output=True, text=True, timeout=60)
    # then it exits with a usage error naming the file and the expected format, and no traceback
    assert proc.returncode == 2
    assert f"signing key file {bad} has 32 bytes; PX4's format is 40" in proc.stderr
    assert "Traceback" not in proc.stderr
