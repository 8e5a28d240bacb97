"""Keep one Python thread state on each of Zenoh's threads that calls back into Python.

zenoh-python runs a callback declared ``indirect=False`` on Zenoh's own (Rust) thread, entering
Python through ``PyGILState_Ensure`` and leaving through ``PyGILState_Release``. A thread Python
has never seen gets a new thread state on entry, and loses it on exit when the count drops to
zero: every sample then pays for a thread state made and freed (in CPython 3.11 and later that
includes a 16 KiB frame stack, mapped and unmapped: two system calls a sample, seen with strace
on a flying companion). One extra ``PyGILState_Ensure``, never released, keeps the count above
zero, so the state is made once per thread and reused for every later sample.

The cost is one thread state per Zenoh thread that ever calls back (a handful per session), kept
until the process exits, as for any thread Python created itself.
"""

from __future__ import annotations

import ctypes
import threading

_pinned: set[int] = set()
_lock = threading.Lock()


def keep_thread_state() -> None:
    """Call from a callback on a foreign thread: its Python thread state then outlives the call.
    Cheap after the first call on a thread (a set lookup)."""
    ident = threading.get_ident()
    if ident in _pinned:
        return
    with _lock:
        if ident not in _pinned:
            ctypes.pythonapi.PyGILState_Ensure()  # held, with the GIL, by the caller: only counts up
            _pinned.add(ident)


def pinned_threads() -> int:
    """How many threads have a kept state (for tests and benchmarks)."""
    return len(_pinned)
