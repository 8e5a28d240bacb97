"""The control thread's real-time scheduling (agent --rt-priority)."""

from __future__ import annotations

import os
import threading

from mass_fleet.agent.scheduling import enter_fifo, leave_fifo


def _in_a_thread(priority: int) -> dict[str, object]:
    seen: dict[str, object] = {}

    def fly() -> None:
        seen["refused"] = enter_fifo(priority)
        seen["during"] = os.sched_getscheduler(0)
        leave_fifo()
        seen["after"] = os.sched_getscheduler(0)

    thread = threading.Thread(target=fly)
    thread.start()
    thread.join()
    return seen


def test_that_the_control_thread_flies_fifo_and_returns_to_normal_scheduling() -> None:
    # when a thread enters FIFO priority 10 and leaves it
    seen = _in_a_thread(10)
    # then it ran FIFO in between (or, without the privilege, was told why and stayed normal)
    if seen["refused"] is None:
        assert seen["during"] == os.SCHED_FIFO
    else:
        assert "CAP_SYS_NICE" in str(seen["refused"])
        assert seen["during"] == os.SCHED_OTHER
    assert seen["after"] == os.SCHED_OTHER
    # and only that thread: the caller's own is untouched
    assert os.sched_getscheduler(0) == os.SCHED_OTHER


def test_that_an_impossible_priority_is_refused_with_the_reason() -> None:
    seen = _in_a_thread(100)
    assert seen["refused"] == "SCHED_FIFO priority 100 refused: Invalid argument (flying at normal priority)"
    assert seen["during"] == os.SCHED_OTHER
