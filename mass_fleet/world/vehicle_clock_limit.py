"""How long a bring-up, a hold for release or a landing may take, and how fast the vehicles' clock may run.

In lockstep the vehicles' clock runs as fast as the CPU lets it, held to a pace against the wall
clock only where something needs one (:class:`WallPace`): the bring-up and landing, whose companions
run on their wall clock, and a flight the user asked to watch at a chosen speed (``up --speedup``).

In lockstep the world runs the vehicles' clock and every process follows it, so a machine short of
CPU (a busy CI runner, ``nice 19``) must slow a run down and never fail it. A limit in wall seconds
would fail it: a fleet at nice 19 beside a busy test suite can climb for minutes of wall time,
well within its climb's limit in vehicle time. So the budget is in vehicle seconds; the wall clock
only ends a wait whose vehicles' clock stopped (a world or a vehicle simulator that hung or died).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

PRE_RELEASE_SPEEDUP = 4.0
"""Lockstep, before release and after the end: the vehicles' clock runs this many times faster than
the wall clock while the companions bring their vehicles up or down. The companions' bring-up runs
on their wall clock (20 Hz), so this must stay well below what keeps their setpoint stream within
the autopilot's COM_OF_LOSS_T (1 s of vehicle time against 1/20 s x 4 = 0.2 s here; 8x lost offboard under load).
A wait that may take ``T`` wall seconds on a machine that keeps this pace may take ``T`` times this
in vehicle seconds (:meth:`VehicleClockLimit.at_pre_release_pace`)."""


@dataclass
class VehicleClockLimit:
    """``budget_s`` of the vehicles' clock from its first reading, and ``stall_s`` of the wall
    clock without it moving. A pure step: the caller reads both clocks."""

    budget_s: float
    stall_s: float
    _first_vehicle_s: float | None = None
    _last_vehicle_s: float | None = None
    _last_move_wall_s: float | None = None

    @classmethod
    def at_pre_release_pace(cls, wall_s: float) -> VehicleClockLimit:
        """The limit for a wait of ``wall_s`` on a machine that keeps PRE_RELEASE_SPEEDUP; its clock
        may stall as long."""
        return cls(budget_s=wall_s * PRE_RELEASE_SPEEDUP, stall_s=wall_s)

    def exceeded(self, wall_s: float, vehicle_s: float | None = None, moved: bool = False) -> str | None:
        """What was exceeded ("480 s of vehicle time"), or None while the wait may go on.

        ``vehicle_s`` is the vehicles' clock now (None before it is known); ``moved`` says the
        vehicle was heard from since the last call (a new message counts before its clock is known)."""
        if self._last_move_wall_s is None or moved:
            self._last_move_wall_s = wall_s
        if vehicle_s is not None:
            if self._first_vehicle_s is None:
                self._first_vehicle_s = vehicle_s
            self._last_vehicle_s = vehicle_s
        if self._first_vehicle_s is not None and self._last_vehicle_s is not None \
                and self._last_vehicle_s - self._first_vehicle_s > self.budget_s:
            return f"{self.budget_s:g} s of vehicle time"
        if wall_s - self._last_move_wall_s > self.stall_s:
            return f"{self.stall_s:g} s (wall clock) without the vehicles' clock moving"
        return None


@dataclass
class WallClockLimit:
    """Realtime: ``limit_s`` of the wall clock from ``start_s``; the vehicles' clock is not asked."""

    limit_s: float
    start_s: float

    def exceeded(self, wall_s: float, vehicle_s: float | None = None, moved: bool = False) -> str | None:
        """What was exceeded ("120 s"), or None while the wait may go on."""
        return f"{self.limit_s:.0f} s" if wall_s - self.start_s > self.limit_s else None


def wait_limit(clock: Literal["realtime", "lockstep"], wall_s: float, now_s: float) -> WallClockLimit | VehicleClockLimit:
    """The limit of a wait given ``wall_s``, begun at ``now_s``: realtime on the wall clock, lockstep
    on the vehicles' clock at the pre-release pace."""
    return VehicleClockLimit.at_pre_release_pace(wall_s) if clock == "lockstep" else WallClockLimit(wall_s, now_s)


@dataclass
class WallPace:
    """Holds a stepped clock to at most one step per ``step_s`` of the wall clock, by deadline from
    ``deadline_s``: a step's own work counts, and a step that took long is not made up for with a
    burst of unpaced ones. A pure step: the caller reads the wall clock and does the waiting."""

    step_s: float
    deadline_s: float

    @classmethod
    def at_speedup(cls, period_s: float, speedup: float, start_s: float) -> WallPace:
        """Steps of ``period_s`` of the vehicles' clock at ``speedup`` times the wall clock, from ``start_s``."""
        return cls(step_s=period_s / speedup, deadline_s=start_s)

    def wait_s(self, now_s: float) -> float:
        """Wall seconds to wait, from ``now_s``, before the next step."""
        self.deadline_s = max(self.deadline_s + self.step_s, now_s - self.step_s)
        return max(0.0, self.deadline_s - now_s)
