"""Real-time scheduling for the control thread, as a companion computer runs it.

On a loaded machine the kernel's fair scheduler can preempt a control tick half-way for several
milliseconds; that, not the work, is the companion's latency tail. PX4 on Linux runs its modules
SCHED_FIFO for the same reason. Only the calling thread is changed (Zenoh's and MAVLink's
threads stay as they are), and only while it flies; it needs root or CAP_SYS_NICE.
"""

from __future__ import annotations

import os


def enter_fifo(priority: int) -> str | None:
    """Make the calling thread SCHED_FIFO at ``priority`` (1-99); None, or why it could not."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except PermissionError:
        return f"SCHED_FIFO priority {priority} refused: needs root or CAP_SYS_NICE (flying at normal priority)"
    except OSError as err:
        return f"SCHED_FIFO priority {priority} refused: {err.strerror} (flying at normal priority)"
    return None


def leave_fifo() -> None:
    """Back to the normal time-sharing policy (a no-op if the thread never left it)."""
    try:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except OSError:
        pass
