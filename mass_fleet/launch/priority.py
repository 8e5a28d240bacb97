"""The vehicles' share of the CPU: what stands in for autopilot hardware runs ahead of the companions.

A real autopilot has a processor of its own, so nothing a companion does can slow its physics or
its telemetry. In a simulated fleet one ``sim-vehicles`` process (or one SITL per agent) shares
the machine's cores with every companion, and the supervisor starts each child in a session of its
own, so that with the kernel's autogroup scheduling (``/proc/sys/kernel/sched_autogroup_enabled``)
each child gets an equal share, however many vehicles it simulates. On an overloaded machine
(hex_19 at 50 Hz realtime on 2 cores) sim-vehicles then ran at a tenth of a core, its clock fell
to 0.37x real time, it was starved for 3.5 s at a stretch (runnable, not run:
``/proc/PID/schedstat``), and the leader's companion gave its vehicle up as lost.

So in realtime the supervisor lowers the nice value of the vehicles' processes (``setpriority``)
and of their autogroup (``/proc/PID/autogroup``): they take what they need first and the
companions share the rest, the way a real fleet degrades (a companion misses ticks, counted in
its log, and its vehicle flies on the last setpoint or fails safe; the vehicle is never lost).
Lowering a nice value needs root or CAP_SYS_NICE; without it the run goes on at equal shares and
says so. Lockstep leaves them as started: the world paces the vehicles there.
"""

from __future__ import annotations

import os
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

VEHICLES_NICE = -15
"""The vehicles' nice value: a weight of 28 ordinary processes, so that sim-vehicles keeps real
time next to 19 companions (measured: 0.37x at 0, 1.00x at -15, hex_19 realtime 50 Hz)."""


@dataclass(frozen=True, slots=True)
class PriorityResult:
    """What the kernel was asked for one process, and whether it agreed."""

    pid: int
    nice: int
    applied: bool
    autogroup: bool
    """True if the process's autogroup was given ``nice`` too (autogroup scheduling on)."""
    error: str | None = None

    def record(self, process: str) -> dict[str, Any]:
        """For result.json: named by ``process`` (its pid is run.json's, and would make two identical
        lockstep runs' results differ)."""
        fields = asdict(self)
        del fields["pid"]
        return {"process": process, **fields}


def give_priority(pid: int, nice: int = VEHICLES_NICE, proc: Path = Path("/proc")) -> PriorityResult:
    """Set ``pid``'s nice value and, where the kernel groups by session, its autogroup's; never
    raises (a refusal is in the result's ``error``)."""
    try:
        os.setpriority(os.PRIO_PROCESS, pid, nice)
    except OSError as exc:
        return PriorityResult(pid, nice, applied=False, autogroup=False, error=f"setpriority: {exc.strerror}")
    return _set_autogroup(pid, nice, proc)


def pass_on_niceness(pid: int, nice: int | None = None, proc: Path = Path("/proc")) -> PriorityResult | None:
    """Give child ``pid``, a session leader, this process's nice value (or ``nice``) for its
    autogroup too; None when that is 0. Never raises.

    A child inherits its parent's nice value, but a new session is a new autogroup, at nice 0, and
    between autogroups only the group's value counts: ``nice -n 19 mass-fleet up`` flew every
    companion at full weight against the rest of the machine, as the test suite's "nice 19"
    background fleets did beside its realtime ones."""
    nice = os.getpriority(os.PRIO_PROCESS, 0) if nice is None else nice
    return None if nice == 0 else _set_autogroup(pid, nice, proc)


def _set_autogroup(pid: int, nice: int, proc: Path) -> PriorityResult:
    group = proc / str(pid) / "autogroup"
    if not group.exists():
        return PriorityResult(pid, nice, applied=True, autogroup=False)
    try:
        group.write_text(f"{nice}\n")
    except OSError as exc:
        return PriorityResult(pid, nice, applied=True, autogroup=False, error=f"{group}: {exc.strerror}")
    return PriorityResult(pid, nice, applied=True, autogroup=True)


def refusal_note(results: list[PriorityResult]) -> str | None:
    """One line for the run's notes if the kernel refused any of ``results``, else None."""
    refused = [r for r in results if r.error is not None]
    if not refused:
        return None
    return (f"the vehicles could not be given CPU priority ({refused[0].error}; needs root or CAP_SYS_NICE): "
            "on an overloaded machine their clock falls behind real time")
