"""Client of sim_vehicles' control channel (JSON lines over TCP): step, place, state.

This is the simulator's own back door, not MAVLink: a lockstep conductor advances the vehicles'
clock with it, and a run places them exactly at their start positions at release. Real SITL or
real airframes have no such channel; the world then runs in realtime only.
"""

from __future__ import annotations

import json
import socket
from typing import Any

from mass_fleet.errors import MassFleetError


class VehicleControlError(MassFleetError):
    """The vehicle simulator's control channel failed or refused a request."""


class VehicleControl:
    def __init__(self, address: str, timeout_s: float = 30.0) -> None:
        host, _, port = address.rpartition(":")
        try:
            self._sock = socket.create_connection((host or "127.0.0.1", int(port)), timeout=timeout_s)
        except (OSError, ValueError) as exc:
            raise VehicleControlError(f"cannot reach the vehicle simulator's control channel at {address}: {exc}") from None
        self._sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._file = self._sock.makefile("rb")
        self.address = address

    def request(self, op: str, **fields: Any) -> dict[str, Any]:
        line = json.dumps({"op": op, **fields}).encode() + b"\n"
        try:
            self._sock.sendall(line)
            reply = self._file.readline()
        except OSError as exc:
            raise VehicleControlError(f"vehicle simulator control channel {self.address}: {exc}") from None
        if not reply:
            raise VehicleControlError(f"vehicle simulator at {self.address} closed its control channel (did it exit?)")
        answer: dict[str, Any] = json.loads(reply)
        if not answer.get("ok"):
            raise VehicleControlError(f"vehicle simulator refused {op}: {answer.get('error', answer)}")
        return answer

    def step(self, dt_us: int, await_sysids: list[int], timeout_s: float, stamp_ms: int | None = None,
             await_offboard: list[int] | None = None, offboard_slack_us: int = 0) -> tuple[int, list[int]]:
        """Advance the vehicles by ``dt_us`` once the awaited ones have a fresh setpoint; (time_us, late).

        With ``stamp_ms`` only setpoints stamped with that time_boot_ms (this tick's) or later count.
        ``await_offboard`` vehicles are awaited only while in PX4 OFFBOARD (bring-up and landing),
        and with ``offboard_slack_us`` only once their newest setpoint would be older than that.
        """
        extra: dict[str, Any] = {"await": await_sysids}
        if await_offboard:
            extra["await_offboard"] = await_offboard
            if offboard_slack_us:
                extra["offboard_slack_us"] = int(offboard_slack_us)
        if stamp_ms is not None:
            extra["await_stamp_ms"] = int(stamp_ms)
        answer = self.request("step", dt_us=dt_us, timeout_s=timeout_s, **extra)
        return int(answer["time_us"]), [int(s) for s in answer.get("late", [])]

    def place(self, sysid: int, north_m: float, east_m: float, down_m: float) -> int:
        return int(self.request("place", sysid=sysid, n=north_m, e=east_m, d=down_m, vn=0.0, ve=0.0, vd=0.0)["time_us"])

    def state(self) -> dict[str, Any]:
        return self.request("state")

    def time_us(self) -> int:
        """The vehicles' clock (sim microseconds since they booted)."""
        return int(self.request("time")["time_us"])

    def close(self) -> None:
        try:
            self._file.close()
            self._sock.close()
        except OSError:
            pass
