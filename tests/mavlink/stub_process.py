"""The sim_vehicles stub as a subprocess on free ports, waited for until it says ``ready``."""

from __future__ import annotations

import os
import subprocess
import sys
import threading
from typing import Any

from stub_control import Control

STARTUP_S = 30.0
"""Upper bound for the stub's `ready` line (it returns as soon as the line is printed)."""


class Stub:
    """`sim-vehicles` subprocess: waits for its `ready` line; stop() terminates, kill() is SIGKILL."""

    def __init__(self, *args: str) -> None:
        exe = os.path.join(os.path.dirname(sys.executable), "sim-vehicles")
        cmd = [exe] if os.path.exists(exe) else [sys.executable, "-m", "sim_vehicles.cli"]
        self.args = list(args)
        self.proc = subprocess.Popen([*cmd, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.lines: list[str] = []
        self.stderr: list[str] = []
        self._ready = threading.Event()
        try:  # never leave the child behind if anything below fails
            threading.Thread(target=self._pump, args=(self.proc.stdout, self.lines, True), daemon=True).start()
            threading.Thread(target=self._pump, args=(self.proc.stderr, self.stderr, False), daemon=True).start()
            if not self._ready.wait(STARTUP_S):
                raise TimeoutError(f"sim-vehicles not ready: {self.lines} {self.stderr[-10:]}")
            self.ctl = Control(self.control_port())
        except BaseException:
            self.proc.kill()
            self.proc.wait(10)
            raise

    @classmethod
    def single(cls, api_port: int, *extra: str) -> Stub:
        """One vehicle streaming its API link to ``127.0.0.1:api_port``, its other ports free."""
        return cls("--count", "1", "--api-port", str(api_port), "--api-bind-port", "0", "--gcs-port", "0", *extra)

    def __enter__(self) -> Stub:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _pump(self, stream: Any, sink: list[str], is_stdout: bool) -> None:
        for line in stream:
            sink.append(line.rstrip())
            if is_stdout and line.startswith("ready"):
                self._ready.set()

    def control_port(self) -> int:
        line = next(x for x in self.lines if x.startswith("control "))
        return int(line.rsplit(":", 1)[1])

    def state(self, sysid: int) -> dict[str, Any]:
        return self.ctl.call("state")["vehicles"][str(sysid)]

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(10)

    def stop(self) -> None:
        ctl = getattr(self, "ctl", None)
        if ctl is not None:
            ctl.close()
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.kill()
