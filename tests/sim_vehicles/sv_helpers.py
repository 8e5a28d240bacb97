"""Test-side MAVLink client and control-channel client: wait on events with deadlines, never sleep."""

from __future__ import annotations

import os
import math
import select
import socket
import threading
import time
from typing import Any, Callable

from pymavlink.dialects.v20 import common as mavlink

from sim_vehicles.server import FleetServer, ServerConfig
from helpers import free_udp_port  # noqa: F401 - the tests here import it from this module
from stub_control import Control  # noqa: F401 - the tests here import it from this module

NAN = math.nan
PX4_OFFBOARD = 6 << 16
PX4_HOLD = (3 << 24) | (4 << 16)
PX4_TAKEOFF = (2 << 24) | (4 << 16)
PX4_LAND = (6 << 24) | (4 << 16)
MASK_VEL_YAW = 2503
MASK_VEL_ACC = 3079  # velocity + acceleration, yaw and yaw-rate ignored
MASK_ACC = 3135
MASK_POS = 2552


class MavClient:
    """A GCS/companion on 127.0.0.1: own UDP socket, pymavlink codec, message buffer."""

    def __init__(self, sysid: int = 245, compid: int = 190, peer: tuple[str, int] | None = None) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 * 1024 * 1024)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.port = self.sock.getsockname()[1]
        self.mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.mav.robust_parsing = True
        self.peer = peer
        self.inbox: list[Any] = []

    def close(self) -> None:
        self.sock.close()

    def _read(self, timeout: float) -> bool:
        ready, _, _ = select.select([self.sock], [], [], max(0.0, timeout))
        if not ready:
            return False
        while True:
            try:
                data, addr = self.sock.recvfrom(65535)
            except BlockingIOError:
                break
            self.peer = self.peer or addr
            for msg in self.mav.parse_buffer(data) or []:
                if msg.get_type() != "BAD_DATA":
                    self.inbox.append(msg)
        return True

    def drain(self) -> list[Any]:
        """Everything that already arrived (after a step reply, all its telemetry has)."""
        self._read(0.0)
        out, self.inbox = self.inbox, []
        return out

    def wait(self, kind: str, cond: Callable[[Any], bool] | None = None, timeout: float = 3.0) -> Any:
        """First buffered-or-arriving message of `kind` satisfying cond; raises on deadline."""
        deadline = time.monotonic() + timeout
        while True:
            for j, msg in enumerate(self.inbox):
                if msg.get_type() == kind and (cond is None or cond(msg)):
                    del self.inbox[: j + 1]
                    return msg
            self.inbox = [m for m in self.inbox if m.get_type() != kind][-2000:]
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise TimeoutError(f"no {kind} within {timeout} s")
            self._read(remaining)

    def send(self, msg: Any) -> None:
        assert self.peer is not None, "no peer yet: wait for a message from the vehicle first"
        self.sock.sendto(msg.pack(self.mav), self.peer)

    def send_raw(self, data: bytes) -> None:
        assert self.peer is not None
        self.sock.sendto(data, self.peer)

    def command(self, cmd: int, *params: float, target: int = 1, target_comp: int = 1,
                timeout: float = 3.0) -> Any:
        p = list(params) + [0.0] * (7 - len(params))
        self.send(mavlink.MAVLink_command_long_message(target, target_comp, cmd, 0, *p))
        return self.wait("COMMAND_ACK", lambda m: m.command == cmd, timeout)

    def setpoint(self, mask: int, pos: tuple[float, float, float] = (0, 0, 0),
                 vel: tuple[float, float, float] = (0, 0, 0), acc: tuple[float, float, float] = (0, 0, 0),
                 yaw: float = 0.0, yaw_rate: float = 0.0, target: int = 1, frame: int = 1, t_ms: int = 0) -> None:
        self.send(mavlink.MAVLink_set_position_target_local_ned_message(
            t_ms, target, 1, frame, mask, *pos, *vel, *acc, yaw, yaw_rate))


class Harness:
    """In-process server (external clock) in a thread, one client per vehicle API link."""

    def __init__(self, count: int = 1, **cfg: Any) -> None:
        self.clients = [MavClient() for _ in range(count)]
        cfg.setdefault("clock", "external")
        cfg.setdefault("gcs_port", 0)
        self.server = FleetServer(ServerConfig(count=count, api_bind_port=0,
                                               api_remote_ports=[c.port for c in self.clients], **cfg))
        self.thread = threading.Thread(target=self.server.run, daemon=True)
        self.thread.start()
        assert self.server.ready.wait(5.0)
        self.ctl = Control(self.server.control.port)  # type: ignore[union-attr]
        for c in self.clients:  # t=0 telemetry tells each client its vehicle's address
            c.wait("HEARTBEAT")

    @property
    def c(self) -> MavClient:
        return self.clients[0]

    def step(self, dt_us: int, await_: list[int] | None = None) -> dict[str, Any]:
        return self.ctl.step(dt_us, await_)

    def run_s(self, seconds: float, dt_us: int = 10_000) -> None:
        for _ in range(int(round(seconds * 1e6 / dt_us))):
            self.ctl.step(dt_us)

    def state(self, sysid: int = 1) -> dict[str, Any]:
        return self.ctl.call("state")["vehicles"][str(sysid)]

    def close(self) -> None:
        self.server.stop()
        self.thread.join(5.0)
        self.ctl.close()
        for c in self.clients:
            c.close()


def airborne_offboard(h: Harness, idx: int = 0, d_m: float = -10.0) -> None:
    """Stream a zero-velocity setpoint, switch to OFFBOARD, arm, teleport to altitude d_m."""
    c = h.clients[idx]
    sysid = idx + 1
    c.setpoint(MASK_VEL_YAW, target=sysid)
    h.step(4000, [sysid])
    assert c.command(176, 1, 6, 0, target=sysid).result == 0
    assert c.command(400, 1, target=sysid).result == 0
    assert h.ctl.call("place", sysid=sysid, n=0.0, e=0.0, d=d_m)["ok"]


class StubProcess:
    """`sim-vehicles` as a subprocess: waits for its `ready` line, always terminates it."""

    def __init__(self, *args: str, timeout: float = 20.0) -> None:
        import subprocess
        import sys

        exe = os.path.join(os.path.dirname(sys.executable), "sim-vehicles")
        self.proc = subprocess.Popen([exe, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.lines: list[str] = []
        self.stderr: list[str] = []
        self._ready = threading.Event()
        threading.Thread(target=self._pump_stdout, daemon=True).start()
        threading.Thread(target=self._pump_stderr, daemon=True).start()
        if not self._ready.wait(timeout):
            self.stop()
            raise TimeoutError(f"sim-vehicles not ready: {self.lines} {self.stderr[-10:]}")

    def _pump_stdout(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.append(line.strip())
            if line.startswith("ready"):
                self._ready.set()

    def _pump_stderr(self) -> None:
        assert self.proc.stderr is not None
        for line in self.proc.stderr:
            self.stderr.append(line)

    def control_port(self) -> int:
        line = next(x for x in self.lines if x.startswith("control "))
        return int(line.rsplit(":", 1)[1])

    def stop(self, timeout: float = 10.0) -> int:
        import subprocess

        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        return self.proc.returncode
