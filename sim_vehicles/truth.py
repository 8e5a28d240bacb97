"""Ground-truth CSV: every vehicle's NED state at every physics sub-step.

The fleet computes collisions and results from it, so it is written from the same arrays the
physics integrates (float64, before any float32 telemetry rounding), flushed at least every 0.25 s
of wall time (a crash loses at most that) and on close.
"""

from __future__ import annotations

import time
from typing import TextIO

import numpy as np

HEADER = "t_s,sysid,n_m,e_m,d_m,vn_m_s,ve_m_s,vd_m_s\n"
FLUSH_EVERY_S = 0.25


class TruthLog:
    """Append-only CSV writer; `close()` flushes (called on SIGTERM/Ctrl-C too)."""

    def __init__(self, path: str, sysids: list[int]) -> None:
        self._file: TextIO = open(path, "w", buffering=1 << 20)  # noqa: SIM115 - closed by close()
        self._file.write(HEADER)
        self._sysids = [str(s) for s in sysids]
        self._flushed = time.monotonic()

    def write(self, t_us: int, pos: np.ndarray, vel: np.ndarray) -> None:
        t = f"{t_us / 1e6:.6f}"
        rows = np.hstack([pos, vel]).tolist()
        self._file.write("".join(
            f"{t},{sid},{r[0]:.6f},{r[1]:.6f},{r[2]:.6f},{r[3]:.6f},{r[4]:.6f},{r[5]:.6f}\n"
            for sid, r in zip(self._sysids, rows)))
        if (now := time.monotonic()) - self._flushed >= FLUSH_EVERY_S:
            self._file.flush()
            self._flushed = now

    def close(self) -> None:
        if not self._file.closed:
            self._file.flush()
            self._file.close()
