"""What one companion's law saw and sent at every control tick: ``logs/agent-<i>.ticks.csv``.

Nothing else records the setpoints against flight time (the tlogs stamp frames with wall time) or
the age of each neighbour's sample the law used, so the run's MCAP (report/mcap_log.py) reads
them from here (:func:`read_tick_log`). One row per tick, columns::

    t_s,tick,phase,n_m,e_m,vn_m_s,ve_m_s,u_n_m_s2,u_e_m_s2,sp_vn_m_s,sp_ve_m_s,scale,neighbours_used,age_<j>_s...

``n_m..ve_m_s`` is the telemetry the law used (fleet frame), ``u`` its acceleration, ``sp_v`` the
velocity setpoint sent, ``age_<j>_s`` the age of neighbour j's newest sample at this tick by the
flight clocks (``t_s`` minus the sample's ``t_s``; empty: none yet). ``tick`` is -1 in realtime.
The file is appended to, so a restarted companion adds its rows to its predecessor's.
"""

from __future__ import annotations

import csv
import itertools
import math
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO

import numpy as np

Pair = Sequence[float] | np.ndarray
"""(north, east)."""
FLUSH_EVERY_S = 1.0
"""Rows reach the disk at least this often (wall clock): a killed companion loses at most this much."""
FIXED_COLUMNS = ("t_s", "tick", "phase", "n_m", "e_m", "vn_m_s", "ve_m_s", "u_n_m_s2", "u_e_m_s2",
                 "sp_vn_m_s", "sp_ve_m_s", "scale", "neighbours_used")


def age_column(neighbour: int) -> str:
    return f"age_{neighbour}_s"


@dataclass
class AgentTicks:
    """One agent's control ticks, in time order (K ticks)."""

    t_s: np.ndarray
    tick: np.ndarray
    """(K,) int; -1 in realtime."""
    phase: list[str]
    pos_m: np.ndarray
    """(K, 2) the telemetry the law used (north, east)."""
    vel_m_s: np.ndarray
    accel_m_s2: np.ndarray
    """(K, 2) the law's u."""
    velocity_setpoints_m_s: np.ndarray
    scale: np.ndarray
    neighbours_used: np.ndarray
    neighbour_ages_s: dict[int, np.ndarray]
    """Neighbour id -> (K,) age of its newest sample (nan: none yet)."""

    def until(self, end_s: float) -> AgentTicks:
        """The ticks before ``end_s``: a tick at the end of the run sends a setpoint that never flies."""
        return self.take(self.t_s < end_s - 1e-9)

    def take(self, keep: np.ndarray) -> AgentTicks:
        """The ticks where the mask ``keep`` is true."""
        return AgentTicks(self.t_s[keep], self.tick[keep], [p for p, k in zip(self.phase, keep, strict=True) if k],
                          self.pos_m[keep], self.vel_m_s[keep], self.accel_m_s2[keep], self.velocity_setpoints_m_s[keep],
                          self.scale[keep], self.neighbours_used[keep],
                          {j: a[keep] for j, a in self.neighbour_ages_s.items()})

    @staticmethod
    def join(parts: Sequence[AgentTicks]) -> AgentTicks:
        """The ticks of ``parts`` (of one agent, at least one), one after the other."""
        def cat(name: str) -> np.ndarray:
            return np.concatenate([getattr(p, name) for p in parts])

        return AgentTicks(cat("t_s"), cat("tick"), [phase for p in parts for phase in p.phase], cat("pos_m"),
                          cat("vel_m_s"), cat("accel_m_s2"), cat("velocity_setpoints_m_s"), cat("scale"),
                          cat("neighbours_used"),
                          {j: np.concatenate([p.neighbour_ages_s[j] for p in parts]) for j in parts[0].neighbour_ages_s})


class TickLogError(ValueError):
    pass


def _parse(row: list[str], phase_at: int) -> list[float] | None:
    """A row's numbers (the phase as nan), or None for a row that is not a whole tick."""
    try:
        return [math.nan if k == phase_at or not v else float(v) for k, v in enumerate(row)]
    except ValueError:
        return None


BLOCK_ROWS = 2_000
""":func:`tick_log_blocks` reads a tick log this many rows at a time."""


def read_tick_log(path: Path) -> AgentTicks:
    """Read ``agent-<i>.ticks.csv`` back whole; rows torn by a killed companion are skipped."""
    return AgentTicks.join(list(tick_log_blocks(path)))


def tick_log_blocks(path: Path, rows: int | None = None) -> Iterator[AgentTicks]:
    """``agent-<i>.ticks.csv`` a block of at most ``rows`` (:data:`BLOCK_ROWS`) rows at a time, at
    least one block (empty for a log with no tick); rows torn by a killed companion are skipped.
    The header is checked before the first block is returned."""
    try:
        fh = path.open(newline="", encoding="utf-8")
    except OSError as exc:
        raise TickLogError(f"cannot read the tick log {path}: {exc}") from None
    with fh:
        try:
            reader = csv.reader(fh)
            header = next(reader, None)
            if header is None or tuple(header[: len(FIXED_COLUMNS)]) != FIXED_COLUMNS:
                raise TickLogError(f"{path} is not a tick log (its header is {header})")
            try:
                neighbours = [int(c[len("age_"):-len("_s")]) for c in header[len(FIXED_COLUMNS):]]
            except ValueError:
                raise TickLogError(f"{path}: header column that is not age_<j>_s: {header}") from None
            first = True
            while (block := list(itertools.islice(reader, rows or BLOCK_ROWS))) or first:
                first = False
                yield _ticks(block, header, neighbours)
        except (OSError, UnicodeDecodeError, csv.Error) as exc:
            raise TickLogError(f"cannot read the tick log {path}: {exc}") from None


def _ticks(rows: list[list[str]], header: list[str], neighbours: list[int]) -> AgentTicks:
    phase_at = FIXED_COLUMNS.index("phase")
    whole = [(r[phase_at], numbers) for r in rows
             if len(r) == len(header) and (numbers := _parse(r, phase_at)) is not None]
    table = np.array([numbers for _, numbers in whole], dtype=float).reshape(len(whole), len(header))

    def column(name: str) -> np.ndarray:
        return table[:, header.index(name)]

    def both(north: str, east: str) -> np.ndarray:
        return np.stack([column(north), column(east)], axis=-1)

    return AgentTicks(
        t_s=column("t_s"), tick=column("tick").astype(int), phase=[phase for phase, _ in whole],
        pos_m=both("n_m", "e_m"), vel_m_s=both("vn_m_s", "ve_m_s"), accel_m_s2=both("u_n_m_s2", "u_e_m_s2"),
        velocity_setpoints_m_s=both("sp_vn_m_s", "sp_ve_m_s"), scale=column("scale"),
        neighbours_used=column("neighbours_used").astype(int),
        neighbour_ages_s={j: column(age_column(j)) for j in neighbours},
    )


def _ends_a_line(path: Path) -> bool:
    with path.open("rb") as fh:
        fh.seek(-1, 2)
        return fh.read(1) == b"\n"


_ROW = "%.6f,%d,%s,%.6f,%.6f,%.6f,%.6f,%.6f,%.6f,%.6f,%.6f,%.6f,%d"
"""The fixed columns of a row. ``%`` formatting, not f-strings: ``f"{x:.6f}"`` of a numpy float
goes through numpy's ``__format__`` at 7 times the cost of a float's (the row's six numpy values
were most of the record's time); ``%.6f`` reads the double directly and writes the same digits."""


class TickLog:
    def __init__(self, path: Path, neighbours: Sequence[int]) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        self.path = path
        self._file: IO[str] | None = path.open("a", encoding="utf-8")
        if self._file.tell() == 0:
            self._file.write(",".join((*FIXED_COLUMNS, *(age_column(j) for j in neighbours))) + "\n")
        elif not _ends_a_line(path):  # a predecessor killed mid-row: its torn row stays alone on its line
            self._file.write("\n")
        self._flushed = time.monotonic()

    def record(self, t_s: float, tick: int, phase: str, pos: Pair, vel: Pair, accel: Pair, velocity_setpoint: Pair,
               scale: float, used: int, ages_s: Sequence[float | None]) -> None:
        """One tick; ``ages_s`` in the header's neighbour order (None: no sample yet)."""
        if self._file is None:
            return
        row = _ROW % (t_s, tick, phase, pos[0], pos[1], vel[0], vel[1], accel[0], accel[1],
                      velocity_setpoint[0], velocity_setpoint[1], scale, used)
        if ages_s:
            row += "," + ",".join("" if a is None else "%.6f" % a for a in ages_s)
        self._file.write(row + "\n")
        if time.monotonic() - self._flushed >= FLUSH_EVERY_S:
            self._file.flush()
            self._flushed = time.monotonic()

    def close(self) -> None:
        """Flush and close; safe to call twice."""
        if self._file is not None:
            self._file.close()
            self._file = None
