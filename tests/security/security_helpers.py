"""Signed and unsigned MAVLink test clients around the sim_vehicles suite's helpers (sv_helpers)."""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable
from typing import Any

sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "sim_vehicles"))
from sv_helpers import MASK_VEL_YAW, Harness, MavClient, airborne_offboard, free_udp_port  # noqa: E402,F401

from mass_fleet.mavlink.signing import now_ticks  # noqa: E402

WAIT_S = 5.0
"""Upper bound for waits that must succeed; they return as soon as the event happens."""


def sign_with(client: MavClient, key: bytes, link_id: int = 0) -> MavClient:
    """Make ``client`` sign everything it sends with ``key`` (a pymavlink companion would)."""
    signing = client.mav.signing
    signing.secret_key = key
    signing.sign_outgoing = True
    signing.link_id = link_id
    signing.timestamp = now_ticks()
    return client


def attacker(h: Harness, key: bytes | None = None, sysid: int = 66) -> MavClient:
    """A client aimed at vehicle 1's API link that has not said anything valid yet (so is no peer)."""
    client = MavClient(sysid=sysid, compid=190, peer=h.server.vehicles[0].links[0].local)
    return sign_with(client, key) if key is not None else client


def wait_state(h: Harness, what: str, predicate: Callable[[dict[str, Any]], bool], timeout_s: float = WAIT_S,
               sysid: int = 1) -> dict[str, Any]:
    """Ask the control channel until ``predicate(vehicle state)``; each call is one round trip, no sleep."""
    deadline = time.monotonic() + timeout_s
    while True:
        state = h.state(sysid)
        if predicate(state):
            return state
        if time.monotonic() > deadline:
            raise AssertionError(f"{what} not seen within {timeout_s} s; vehicle state {state}")


def counter(state: dict[str, Any], name: str) -> int:
    return int(state["counters"].get(name, 0))


class StubThread:
    """sim-vehicles in-process on the external clock, streaming vehicle 1 to ``remote_port`` (a VehicleClient)."""

    def __init__(self, remote_port: int, signing_key_file: str | None = None) -> None:
        import threading

        from sim_vehicles.server import FleetServer, ServerConfig
        from sv_helpers import Control

        self.server = FleetServer(ServerConfig(count=1, api_bind_port=0, gcs_port=0, api_remote_ports=[remote_port],
                                               clock="external", signing_key_file=signing_key_file))
        self.thread = threading.Thread(target=self.server.run, daemon=True)
        self.thread.start()
        assert self.server.ready.wait(WAIT_S)
        self.ctl = Control(self.server.control.port)  # type: ignore[union-attr]

    def state(self) -> dict[str, Any]:
        return self.ctl.call("state")["vehicles"]["1"]

    def close(self) -> None:
        self.server.stop()
        self.thread.join(WAIT_S)
        self.ctl.close()


class RouterProcess:
    """`mass-fleet router --listen EP --secrets DIR` as a process; its stderr is drained by a thread."""

    STARTUP_S = 30.0

    def __init__(self, endpoint: str, secrets_dir: str) -> None:
        import subprocess
        import threading

        self.endpoint = endpoint
        self.lines: list[str] = []
        self._listening = threading.Event()
        self.proc = subprocess.Popen([sys.executable, "-m", "mass_fleet", "router", "--listen", endpoint,
                                      "--secrets", secrets_dir], stderr=subprocess.PIPE, text=True)
        threading.Thread(target=self._pump, daemon=True).start()
        if not self._listening.wait(self.STARTUP_S):
            self.stop()
            raise AssertionError(f"router never listened: {self.lines}")

    def _pump(self) -> None:
        assert self.proc.stderr is not None
        for line in self.proc.stderr:
            self.lines.append(line.rstrip())
            if line.startswith("router listening on"):
                self._listening.set()

    def stop(self) -> None:
        import subprocess

        self.proc.terminate()
        try:
            self.proc.wait(WAIT_S)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(WAIT_S)
