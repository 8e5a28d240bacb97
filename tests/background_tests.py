"""Tests that run on the wall clock, run in a background thread from the end of collection.

A realtime fleet's test lasts as long as its flight, and a conversation with a vehicle as long as
its script, and both mostly wait: the processes they start sleep between ticks while pytest runs
the rest of the suite on one core. So a test marked ``background`` is called, one at a time in
collection order, on a thread of its own as soon as collection ends, and its place in the suite
waits for its outcome and reports it: its assertions, traceback and printed figures are the
test's, as if it ran there. One at a time, so that the suite's realtime fleets never share the
cores with each other. A test whose point is a load of its own making stays in the foreground
(the fleet next to CPU hogs), and so does one whose work runs in this process or in its session, which is
the kernel's unit of CPU share (autogroup scheduling): the fuzzing attacker and the router it
attacks through, the lossy relay and the vehicles behind it (moved here, that test once lost a
vehicle to its offboard failsafe in the bring-up). ``up`` itself runs in a session of its own
(fleet_checks.up).

What such a test may use: its ``parametrize`` arguments and ``tmp_path``, no other fixture; it must
not need the main thread (an in-process supervisor's signal handlers do) and must end what it
starts itself. :func:`check` refuses the rest at collection. A test run alone, or with ``-k``,
still runs this way: it starts at once.
"""

from __future__ import annotations

import builtins
import inspect
import io
import threading
import time
from concurrent.futures import Future
from types import ModuleType

import pytest

MARK = "background"
WAIT_S = 1800.0
"""The longest a test's place waits for it: every background test before it, each bounded by
``up``'s own timeout (fleet_checks.UP_TIMEOUT_S), may still be ahead of it."""


def _params(item: pytest.Item) -> dict[str, object]:
    callspec = getattr(item, "callspec", None)
    return {} if callspec is None else dict(callspec.params)


def check(item: pytest.Item) -> str | None:
    """Why ``item`` cannot run in the background, or None."""
    if not isinstance(item, pytest.Function) or item.cls is not None:
        return "only a test function at module level can run in the background"
    if not set(inspect.signature(item.obj).parameters) <= {"tmp_path", *_params(item)}:
        return "a background test takes its parameters and tmp_path, and no other fixture"
    return None


class _ThreadPrint:
    """A test module's ``print``: from a background thread into that test's buffer, from any other
    thread the ordinary print."""

    def __init__(self) -> None:
        self.buffers: dict[int, io.StringIO] = {}

    def __call__(self, *args: object, **kwargs: object) -> None:
        buffer = self.buffers.get(threading.get_ident())
        if buffer is not None and kwargs.get("file") is None:
            kwargs["file"] = buffer
        builtins.print(*args, **kwargs)  # type: ignore[call-overload]


class BackgroundTests:
    """The session's background tests: :meth:`start` runs them in order on one thread,
    :meth:`outcome` waits for one and raises what it raised, :meth:`stop` lets none begin and waits
    for the one in flight to end what it started (a fleet's is ended first: fleet_checks.stop_all)."""

    def __init__(self, items: list[pytest.Function], tmp_path_factory: pytest.TempPathFactory) -> None:
        self._items = items
        self._tmp = tmp_path_factory
        self._done: dict[str, Future[str]] = {item.nodeid: Future() for item in items}
        self._times: dict[str, tuple[float, float]] = {}
        self._started_at = 0.0
        self._stopped = threading.Event()
        self._thread = threading.Thread(target=self._run_all, name="background-tests", daemon=True)
        self._prints: dict[str, _ThreadPrint] = {}
        for item in items:
            self._hook_print(item.module)

    def _hook_print(self, module: ModuleType) -> None:
        if module.__name__ not in self._prints:
            self._prints[module.__name__] = _ThreadPrint()
            module.print = self._prints[module.__name__]  # type: ignore[attr-defined]

    def __contains__(self, item: pytest.Item) -> bool:
        return item.nodeid in self._done

    def start(self) -> None:
        self._started_at = time.monotonic()
        self._thread.start()

    def _run_all(self) -> None:
        for item in self._items:
            self._run(item)

    def _run(self, item: pytest.Function) -> None:
        done = self._done[item.nodeid]
        if self._stopped.is_set():
            done.set_exception(RuntimeError("the session ended before this background test began"))
            return
        began = time.monotonic()
        printed = io.StringIO()
        prints = self._prints[item.module.__name__]
        prints.buffers[threading.get_ident()] = printed
        try:
            args = _params(item)
            if "tmp_path" in inspect.signature(item.obj).parameters:
                args["tmp_path"] = self._tmp.mktemp(item.originalname[:30], numbered=True)
            item.obj(**args)
        except BaseException as exc:  # noqa: BLE001 - a test's failure, reported at its place
            exc.add_note(f"(run in the background: tests/background_tests.py)\n{printed.getvalue()}")
            done.set_exception(exc)
        else:
            done.set_result(printed.getvalue())
        finally:
            del prints.buffers[threading.get_ident()]
            self._times[item.nodeid] = (began - self._started_at, time.monotonic() - began)

    def outcome(self, item: pytest.Item) -> None:
        """Wait for ``item``'s background run: print what it printed, raise what it raised. When it
        began (seconds after collection) and how long it took go to the item's ``user_properties``
        (``--junitxml`` writes them)."""
        try:
            printed = self._done[item.nodeid].result(WAIT_S)
        except TimeoutError:
            pytest.fail(f"{item.nodeid} did not finish in the background within {WAIT_S:.0f} s")
        finally:
            if item.nodeid in self._times:
                began, took = self._times[item.nodeid]
                item.user_properties += [("background_began_s", round(began, 1)), ("background_took_s", round(took, 1))]
        print(printed, end="")

    def stop(self, timeout_s: float = 120.0) -> None:
        self._stopped.set()
        if self._thread.is_alive():
            self._thread.join(timeout_s)

