"""Vehicles the fleet did not start: ``sim-vehicles`` run by a test, as a user runs PX4 SITL.

:class:`ExternalStubs` starts one ``sim-vehicles`` process (PX4 or ArduPilot profile, realtime
clock), waits for its ``ready`` line (read as it arrives, with a deadline), and gives the URLs the
companions connect to; leaving the context stops it (SIGTERM, then SIGKILL).
"""

from __future__ import annotations

import os
import queue
import re
import signal
import subprocess
import sys
import threading
from pathlib import Path

from mass_fleet.launch.ports import reserve_udp_block


class ExternalStubs:
    def __init__(self, spawns: list[tuple[float, float]], log: Path, *, autopilot: str = "px4",
                 send_to_base: int | None = None, sysid_base: int = 1, extra: tuple[str, ...] = ()) -> None:
        """``send_to_base``: vehicle i streams to 127.0.0.1:(base + i) (a relay, say); default: a
        free block, which is then also where the companions listen."""
        self.spawns, self.log, self.autopilot = spawns, log, autopilot
        self.send_to_base, self.sysid_base, self.extra = send_to_base, sysid_base, extra
        self.listen_base: int | None = None
        self.proc: subprocess.Popen[str] | None = None
        self.lines: queue.Queue[str] = queue.Queue()
        self.seen: list[str] = []

    @property
    def urls(self) -> list[str]:
        """Where the companions listen (PX4's API-link convention: udpin on the port the vehicle sends to)."""
        assert self.listen_base is not None
        return [f"udpin://127.0.0.1:{self.listen_base + i}" for i in range(len(self.spawns))]

    def __enter__(self) -> ExternalStubs:
        with reserve_udp_block(len(self.spawns)) as block:
            self.listen_base = block.base
        send_to = self.send_to_base if self.send_to_base is not None else self.listen_base
        argv = [sys.executable, "-m", "sim_vehicles", "--count", str(len(self.spawns)), "--autopilot", self.autopilot,
                "--api-port", str(send_to), "--api-bind-port", "0", "--gcs-port", "0",
                "--sysid-base", str(self.sysid_base), *[f"--start={n:g},{e:g}" for n, e in self.spawns],
                "--clock", "realtime", *self.extra]
        self.log.parent.mkdir(parents=True, exist_ok=True)
        self.proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                     start_new_session=True)
        threading.Thread(target=self._read, daemon=True).start()
        self.wait_for(r"^ready\b", 60)
        return self

    def _read(self) -> None:
        assert self.proc is not None and self.proc.stdout is not None
        with self.log.open("w") as out:
            for line in self.proc.stdout:
                out.write(line)
                out.flush()
                self.lines.put(line.rstrip("\n"))

    def wait_for(self, pattern: str, timeout_s: float) -> str:
        """The first line (seen or coming) matching ``pattern``; fails after ``timeout_s``."""
        for line in self.seen:
            if re.search(pattern, line):
                return line
        while True:
            try:
                line = self.lines.get(timeout=timeout_s)
            except queue.Empty:
                raise AssertionError(f"sim-vehicles printed no line matching {pattern!r} in {timeout_s} s; "
                                     f"last lines: {self.seen[-5:]}") from None
            self.seen.append(line)
            if re.search(pattern, line):
                return line

    def kill(self) -> None:
        """A crash: SIGKILL, no goodbye."""
        assert self.proc is not None
        os.killpg(self.proc.pid, signal.SIGKILL)
        self.proc.wait(10)

    def __exit__(self, *exc: object) -> None:
        if self.proc is None or self.proc.poll() is not None:
            return
        os.killpg(self.proc.pid, signal.SIGTERM)
        try:
            self.proc.wait(10)
        except subprocess.TimeoutExpired:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait(10)
