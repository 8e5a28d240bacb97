"""The control thread's real-time scheduling (agent --rt-priority)."""

from __future__ import annotations

import os
import threading

from mass_fleet.agent.scheduling import enter_fifo, leave_fifo


def _policy(tid: int = 0) -> int:
    """The thread's policy without the reset-on-fork flag FIFO is entered with."""
    return os.sched_getscheduler(tid) & ~os.SCHED_RESET_ON_FORK


def _in_a_thread(priority: int) -> dict[str, object]:
    seen: dict[str, object] = {}
    caller = threading.get_native_id()

    def fly() -> None:
        seen["refused"] = enter_fifo(priority)
        seen["during"] = _policy()
        seen["caller_during"] = (_policy(caller), os.sched_getparam(caller).sched_priority)
        leave_fifo()
        seen["after"] = _policy()
        seen["caller_after"] = _policy(caller)

    thread = threading.Thread(target=fly)
    thread.start()
    thread.join()
    return seen


def test_that_the_control_thread_flies_fifo_above_the_others_and_all_return_to_normal() -> None:
    # when a thread enters FIFO priority 10 and leaves it
    seen = _in_a_thread(10)
    # then it ran FIFO in between, and the process's other threads (here the caller's) FIFO one
    # below (or, without the privilege, it was told why and every thread stayed normal)
    if seen["refused"] is None:
        assert seen["during"] == os.SCHED_FIFO
        assert seen["caller_during"] == (os.SCHED_FIFO, 9)
    else:
        assert "CAP_SYS_NICE" in str(seen["refused"])
        assert seen["during"] == os.SCHED_OTHER
        assert seen["caller_during"] == (os.SCHED_OTHER, 0)
    # and afterwards every thread is back to normal scheduling
    assert seen["after"] == os.SCHED_OTHER and seen["caller_after"] == os.SCHED_OTHER
    assert _policy() == os.SCHED_OTHER


def test_that_an_impossible_priority_is_refused_with_the_reason() -> None:
    seen = _in_a_thread(100)
    assert seen["refused"] == "SCHED_FIFO priority 100 refused: Invalid argument (flying at normal priority)"
    assert seen["during"] == os.SCHED_OTHER
