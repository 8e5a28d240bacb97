"""The vehicle stub's JSON-lines control channel (step, place, state), as the tests drive it.

One client for every test folder (tests/ is on the path: tests/conftest.py); the stub's side is
sim_vehicles/control.py, and the world's own client is mass_fleet/world/vehicle_control.py.
"""

from __future__ import annotations

import json
import socket
from typing import Any


class Control:
    """Line-JSON client for the stub's control channel on 127.0.0.1:``port``."""

    def __init__(self, port: int) -> None:
        self.sock = socket.create_connection(("127.0.0.1", port), timeout=10.0)
        self.file = self.sock.makefile("rb")

    def call(self, op: str, **kw: Any) -> dict[str, Any]:
        self.sock.sendall((json.dumps({"op": op, **kw}) + "\n").encode())
        return self.raw_reply()

    def raw_reply(self) -> dict[str, Any]:
        line = self.file.readline()
        assert line, "control channel closed"
        reply: dict[str, Any] = json.loads(line)
        return reply

    def step(self, dt_us: int, await_: list[int] | None = None, timeout_s: float = 2.0) -> dict[str, Any]:
        reply = self.call("step", dt_us=dt_us, timeout_s=timeout_s, **({"await": await_} if await_ else {}))
        assert reply["ok"], reply
        return reply

    def close(self) -> None:
        try:
            self.file.close()
            self.sock.close()
        except OSError:
            pass
