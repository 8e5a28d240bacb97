"""Lockstep fleets flown in the background, at the lowest CPU priority, while the suite goes on.

A lockstep run's figures do not depend on how fast it flies (the tests hold it to the simulator
bit for bit, and to itself), so the six canonical runs - a third of the suite's time when they
held it up - fly from the end of collection under ``nice 19`` and use the CPU the foreground tests
leave: pytest runs its own tests on one of the two cores, and realtime fleets idle between ticks.
A realtime test beside them keeps its CPU (against a busy nice-0 task the kernel gives a nice-19
one 1.5 %), and a lockstep fleet slowed that much still flies its figures: its only clocks are
the vehicles' and timeouts of seconds per tick. The tests that judge the runs wait for them.
"""

from __future__ import annotations

import subprocess
import threading
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path

from fleet_checks import up

NICE = 19


class BackgroundFleets:
    """``up --clock lockstep`` for each named scenario, ``at_once`` at a time, started on
    :meth:`start`; :meth:`result` waits for one; :meth:`stop` ends what still flies."""

    def __init__(self, root: Path, scenarios: dict[str, Path], at_once: int,
                 on_start: dict[str, Callable[[Path], None]] | None = None) -> None:
        self.root = root
        self.scenarios = scenarios
        self.on_start = on_start or {}
        self._pool = ThreadPoolExecutor(at_once, thread_name_prefix="background-fleet")
        self._runs: dict[str, Future[subprocess.CompletedProcess[str]]] = {}
        self._procs: list[subprocess.Popen[str]] = []
        self._lock = threading.Lock()
        self._stopped = False

    def start(self) -> None:
        for name, scenario in self.scenarios.items():
            self._runs[name] = self._pool.submit(self._fly, name, scenario)

    def _fly(self, name: str, scenario: Path) -> subprocess.CompletedProcess[str]:
        with self._lock:
            if self._stopped:
                raise RuntimeError("the session ended before this run began")
        return up(scenario, self.root / name, "lockstep", on_start=self.on_start.get(name), nice=NICE,
                  on_process=self._keep)

    def _keep(self, proc: subprocess.Popen[str]) -> None:
        with self._lock:
            self._procs.append(proc)
            if self._stopped:
                proc.terminate()

    def result(self, name: str, timeout_s: float) -> tuple[subprocess.CompletedProcess[str], Path]:
        """The finished run of ``name`` and its output folder (raises TimeoutError after ``timeout_s``)."""
        return self._runs[name].result(timeout_s), self.root / name

    def stop(self) -> None:
        """Terminate what still flies (``up`` stops its fleet on SIGTERM) and wait for the threads."""
        with self._lock:
            self._stopped = True
            for proc in self._procs:
                if proc.poll() is None:
                    proc.terminate()
        self._pool.shutdown(wait=True, cancel_futures=True)
