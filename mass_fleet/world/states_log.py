"""The fleet as its companions reported it, one row per agent per world tick: ``states.csv``.

With the built-in stubs the result comes from the vehicles' physics-rate truth log; an external
vehicle (SITL, a real airframe) keeps no truth log we can read, so this log is what the result of
such a run is computed from. Each row is the agent's newest state (its telemetry position in the
fleet frame) propagated by its velocity to the tick's time, so every tick has every agent even if
one stopped reporting (its last row repeats: a vehicle that lost its companion holds position).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import IO

from mass_fleet.comms.endpoint_base import Received

HEADER = "t_s,agent,n_m,e_m,vn_m_s,ve_m_s,reported_t_s\n"
FLUSH_EVERY_S = 1.0
"""Rows reach the disk at least this often (wall clock): a killed world loses at most this much."""


class StatesLog:
    def __init__(self, path: Path, agents: int) -> None:
        self.path = path
        self.agents = agents
        self._file: IO[str] | None = path.open("w", encoding="utf-8")
        self._file.write(HEADER)
        self._flushed = time.monotonic()
        self.rows = 0

    def record(self, t_s: float, snapshot: dict[int, Received]) -> None:
        """One row per agent at tick time ``t_s``, once every agent has reported at least once."""
        if self._file is None or len(snapshot) < self.agents:
            return
        lines = []
        for i in range(1, self.agents + 1):
            s = snapshot[i].state
            dt = t_s - s.t_s if s.t_s >= 0 else 0.0
            lines.append(f"{t_s:.6f},{i},{s.pos_m[0] + s.vel_m_s[0] * dt:.6f},{s.pos_m[1] + s.vel_m_s[1] * dt:.6f},"
                         f"{s.vel_m_s[0]:.6f},{s.vel_m_s[1]:.6f},{s.t_s:.6f}\n")
        self._file.write("".join(lines))
        self.rows += 1
        if time.monotonic() - self._flushed >= FLUSH_EVERY_S:
            self._file.flush()
            self._flushed = time.monotonic()

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None
