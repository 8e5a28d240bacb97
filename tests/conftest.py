"""The tests' shared set-up: their helpers on the path, and the simulator's kernels compiled in the
background from the end of collection.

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

REPO = Path(__file__).resolve().parent.parent
_warm_up: subprocess.Popen | None = None


def pytest_collection_finish(session: pytest.Session) -> None:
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


def pytest_sessionfinish(session: pytest.Session) -> None:
    if _warm_up is not None and _warm_up.poll() is None:
        _warm_up.kill()
        _warm_up.wait()
