"""The tests' shared set-up: their helpers on the path, the tests marked ``background`` started
(background_tests.py), and the simulator's kernels compiled in the background from the end of
collection.

In a fresh clone numba's cache is empty, and the first test that simulates waited for the compile
(110 s of the last fresh-clone suite), while the tests before it, none of which simulate, left a
core idle. ``cache=True`` (mass_fleet/core/jit.py) writes the machine code beside the sources, so
one short ``sim`` run in a process of its own compiles it for every later process; a test that
gets there first compiles it itself, as before."""

import importlib.util
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

import background_tests  # noqa: E402 - from the path just set

REPO = Path(__file__).resolve().parent.parent
_warm_up: subprocess.Popen | None = None


def _start_the_kernel_warm_up(session: pytest.Session) -> None:
    global _warm_up
    if (session.config.option.collectonly or os.environ.get("MASS_FLEET_JIT", "1") == "0"
            or importlib.util.find_spec("numba") is None):
        return
    out = session.config._tmp_path_factory.mktemp("kernels")  # noqa: SLF001 - pytest's own
    command = [sys.executable, "-m", "mass_fleet", "sim", str(REPO / "scenarios" / "static.yaml"), "--no-plots",
               "--no-mcap", "--out", str(out), "--set", "run.duration_s=0.5"]
    if nice := shutil.which("nice"):  # below the tests, above the background fleets (tests/system/conftest.py)
        command = [nice, "-n", "5", *command]
    _warm_up = subprocess.Popen(command, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


@pytest.hookimpl(trylast=True)  # after tests/system/conftest.py's has ended the fleets
def pytest_sessionfinish(session: pytest.Session) -> None:
    if (tests := getattr(session.config, "background_tests", None)) is not None:
        tests.stop()
    if _warm_up is not None and _warm_up.poll() is None:
        _warm_up.kill()
        _warm_up.wait()


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        if item.get_closest_marker(background_tests.MARK) is not None:
            if (why := background_tests.check(item)) is not None:
                raise pytest.UsageError(f"{item.nodeid}: {why} (tests/background_tests.py)")
            item.add_marker(pytest.mark.timeout(background_tests.WAIT_S + 60))


def pytest_collection_finish(session: pytest.Session) -> None:
    _start_the_kernel_warm_up(session)
    marked = [item for item in session.items if item.get_closest_marker(background_tests.MARK) is not None]
    if marked and not session.config.option.collectonly:
        tests = background_tests.BackgroundTests(marked, session.config._tmp_path_factory)  # type: ignore[arg-type]  # noqa: SLF001
        session.config.background_tests = tests  # type: ignore[attr-defined]
        tests.start()


@pytest.hookimpl(tryfirst=True)
def pytest_pyfunc_call(pyfuncitem: pytest.Function) -> bool | None:
    tests = getattr(pyfuncitem.config, "background_tests", None)
    if tests is None or pyfuncitem not in tests:
        return None
    tests.outcome(pyfuncitem)
    return True
