"""Real-time scheduling for the control thread, as a companion computer runs it.

On a loaded machine the kernel's fair scheduler can preempt a control tick half-way for several
milliseconds; that, not the work, is the companion's latency tail. PX4 on Linux runs its modules
SCHED_FIFO for the same reason. Only while it flies; it needs root or CAP_SYS_NICE.

The process's other threads (Zenoh's) go one priority below the control thread. Left at normal
priority they were preempted by the machine's other load while holding the GIL or the neighbour
data the control thread waits for: next to two CPU hogs the FIFO control thread then missed
0.3-1.9 % of its ticks, and on another run two companions lost OFFBOARD to COM_OF_LOSS_T. With
them one below: 0-1 missed ticks of 6 150, p99 0.55-0.78 ms (static.yaml, realtime, 100 Hz).

It makes no fleet that needs more than the cores hold: hex_19's FIFO companions kept every deadline
and took the CPU from the vehicle simulator instead, whose clock fell to 0.73x real time. Putting
the simulator, world and router FIFO too was worse: the kernel's own network work starved, and the
neighbours' data with it.
"""

from __future__ import annotations

import os
import threading


def enter_fifo(priority: int) -> str | None:
    """Make the calling thread SCHED_FIFO at ``priority`` (1-99) and this process's other threads
    one below it (at least 1); None, or why it could not."""
    refused = _fifo(0, priority)
    if refused is None:
        for tid in _other_threads():
            _fifo(tid, max(1, priority - 1))
    return refused


def leave_fifo() -> None:
    """Every thread of this process back to the normal time-sharing policy (a no-op for those
    that never left it)."""
    for tid in (0, *_other_threads()):
        try:
            os.sched_setscheduler(tid, os.SCHED_OTHER, os.sched_param(0))
        except OSError:
            pass


def _fifo(tid: int, priority: int) -> str | None:
    """One thread SCHED_FIFO; its children, if it forks, start at normal priority."""
    try:
        os.sched_setscheduler(tid, os.SCHED_FIFO | os.SCHED_RESET_ON_FORK, os.sched_param(priority))
    except ProcessLookupError:  # a thread that ended since the listing
        return None
    except PermissionError:
        return f"SCHED_FIFO priority {priority} refused: needs root or CAP_SYS_NICE (flying at normal priority)"
    except OSError as err:
        return f"SCHED_FIFO priority {priority} refused: {err.strerror} (flying at normal priority)"
    return None


def _other_threads() -> list[int]:
    """This process's threads but the caller (Linux thread ids)."""
    me = threading.get_native_id()
    return [tid for tid in map(int, os.listdir("/proc/self/task")) if tid != me]
