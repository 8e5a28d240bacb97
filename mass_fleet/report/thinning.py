"""Fewer samples of a stream that arrives in blocks: at a rate, or at most so many, evenly.

A run's recording streams through these on its way to the files (report/run_stream.py): the
record rate (``--record-rate``) keeps the first physics sample of every record period, run.mcap's
channels the first of every period of theirs, and the plots and ``/paths`` at most a bounded
number, so no output holds more in memory than a block and a bounded buffer, however long the run.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from mass_fleet.sim.simulator import Trajectory


def take(trajectory: Trajectory, index: np.ndarray | Sequence[int] | slice) -> Trajectory:
    """The samples ``index`` of ``trajectory``."""
    return Trajectory(*(getattr(trajectory, f)[index] for f in Trajectory.__dataclass_fields__))


def join(parts: Sequence[Trajectory]) -> Trajectory:
    """The samples of ``parts``, one after the other."""
    return Trajectory(*(np.concatenate([getattr(p, f) for p in parts]) for f in Trajectory.__dataclass_fields__))


class RateThinning:
    """The first sample of every ``period_s`` interval of time (``floor(t / period)``), as
    :func:`mass_fleet.report.flight_log.sample_indices` picks them from a whole series, for a
    series fed a block at a time. ``period_s=None`` keeps every sample.

    The last sample of a series is the caller's to add (:attr:`last_kept` says whether it was).
    """

    def __init__(self, period_s: float | None) -> None:
        self.period_s = period_s
        self._last_bin = -math.inf
        self.last_kept = True
        """Whether the last sample fed was kept."""

    def keep(self, t_s: np.ndarray) -> np.ndarray:
        """Indices into ``t_s`` (the next block's times) of the samples to keep."""
        if len(t_s) == 0:
            return np.zeros(0, dtype=int)
        if self.period_s is None:
            return np.arange(len(t_s))
        bins = np.floor(np.asarray(t_s) / self.period_s + 1e-6)
        keep = np.concatenate([[bins[0] > self._last_bin], bins[1:] > bins[:-1]])
        self._last_bin = float(bins[-1])
        self.last_kept = bool(keep[-1])
        return np.flatnonzero(keep)


class EvenThinning:
    """At most ``max_samples`` (+1) samples of a trajectory fed a block at a time: every
    ``stride``-th sample, the stride doubling whenever the kept ones would exceed the bound, and
    the last sample fed. Until the bound is reached every sample is kept."""

    def __init__(self, max_samples: int) -> None:
        if max_samples < 2:
            raise ValueError(f"max_samples: must be at least 2, got {max_samples}")
        self.max_samples = max_samples
        self.stride = 1
        self._seen = 0
        self._parts: list[Trajectory] = []
        self._count = 0
        self._tail: Trajectory | None = None

    def feed(self, block: Trajectory) -> None:
        n = len(block.t_s)
        if n == 0:
            return
        index = np.arange(self._seen, self._seen + n)
        self._seen += n
        keep = np.flatnonzero(index % self.stride == 0)
        if len(keep):
            self._parts.append(take(block, keep))
            self._count += len(keep)
        self._tail = take(block, slice(n - 1, n))
        while self._count > self.max_samples:  # kept: samples 0, s, 2s, ...: every other one is a multiple of 2s
            kept = take(join(self._parts), slice(None, None, 2))
            self._parts, self._count, self.stride = [kept], len(kept.t_s), 2 * self.stride

    def result(self) -> Trajectory | None:
        """The samples kept, and the last one fed; None if nothing was fed."""
        if self._tail is None:
            return None
        parts = list(self._parts)
        if (self._seen - 1) % self.stride != 0:
            parts.append(self._tail)
        return join(parts)
