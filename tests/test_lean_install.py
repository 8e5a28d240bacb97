"""What runs on a base install (``pip install mass-fleet``, no extras): the companion, the fleet,
``sim --no-plots``; and what a missing extra says.

Each test runs mass-fleet in a child process whose ``sitecustomize`` puts a finder first on
``sys.meta_path`` that refuses the extras' libraries, as if they were not installed; every Python
process that child starts (``up``'s companions, world, vehicles) inherits it.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from helpers import REPO
from mass_fleet.config import load_scenario
from mass_fleet.report.run_output import PLOT_NAMES
from mass_fleet.sim.simulator import simulate

REPORT = ("matplotlib", "PIL", "rich", "mcap", "orjson", "pyulog")
SIM = ("numba", "llvmlite")
SMALL = REPO / "tests" / "system" / "small_fleet.yaml"

BLOCKER = '''
import os, sys

BLOCKED = set(os.environ["MASS_FLEET_TEST_BLOCKED"].split(","))


class NotInstalled:
    """Refuses the blocked top-level packages, as an install without them would."""

    def find_spec(self, name, path=None, target=None):
        if name.partition(".")[0] in BLOCKED:
            raise ModuleNotFoundError(f"No module named {name!r} (blocked by the test)", name=name)
        return None


sys.meta_path.insert(0, NotInstalled())
'''


@pytest.fixture
def without(tmp_path: Path):
    """``without(*packages)``: the environment of a child process in which those cannot be imported."""
    site = tmp_path / "site"
    site.mkdir()
    (site / "sitecustomize.py").write_text(BLOCKER)

    def env(*packages: str) -> dict[str, str]:
        return {**os.environ, "MASS_FLEET_TEST_BLOCKED": ",".join(packages),
                "PYTHONPATH": os.pathsep.join([str(site), str(REPO)])}
    return env


def run(env: dict[str, str], *args: str, code: str | None = None) -> subprocess.CompletedProcess[str]:
    argv = [sys.executable, "-c", code] if code else [sys.executable, "-m", "mass_fleet", *args]
    return subprocess.run(argv, env=env, cwd=REPO, capture_output=True, text=True, timeout=300)


def test_that_the_blocker_really_blocks(without) -> None:
    # given the blocker; when importing a blocked package; then it is not found (else every test here passes vacuously)
    done = run(without(*REPORT), code="import matplotlib")
    assert done.returncode == 1 and "No module named 'matplotlib' (blocked by the test)" in done.stderr


def test_that_the_companion_imports_and_starts_without_any_extra(without) -> None:
    # given no report and no sim extra; when the agent command and its whole module graph load
    env = without(*REPORT, *SIM)
    helped = run(env, "agent", "--help")
    graph = run(env, code=(
        "import os, sys; os.environ['MASS_FLEET_JIT'] = '0'\n"
        "from mass_fleet.agent.node import AgentConfig, AgentNode\n"
        "from mass_fleet.comms.zenoh_bus import ZenohBus\n"
        "from mass_fleet.config import build\n"
        "from mass_fleet.launch.sitl import PX4_API_REMOTE_BASE\n"
        "from mass_fleet.security import load_secrets\n"
        "import mass_fleet.world.conductor, sim_vehicles.server\n"
        f"print(sorted({{m.partition('.')[0] for m in sys.modules}} & {set(REPORT + SIM)!r}))"))
    bad_id = run(env, "agent", str(SMALL), "--id", "9")  # runs the command's body up to the scenario check
    # then each works and none of the extras was even looked at
    assert helped.returncode == 0 and "One agent's companion process" in helped.stdout, helped.stderr
    assert graph.returncode == 0 and graph.stdout.strip() == "[]", graph.stderr
    assert bad_id.returncode == 2 and "the scenario has agents 1..4" in bad_id.stderr, bad_id.stderr
    assert "Traceback" not in bad_id.stderr


def test_that_sim_plots_without_the_report_extra_name_the_extra_and_write_nothing(without, tmp_path: Path) -> None:
    done = run(without(*REPORT), "sim", str(SMALL), "--out", str(tmp_path / "run"))
    assert done.returncode == 1, done.stderr
    assert done.stderr.strip() == ("mass-fleet: mass-fleet sim plots need the report extra (matplotlib is not "
                                   "installed): pip install 'mass-fleet[report]', or pass --no-plots")
    assert not (tmp_path / "run").exists()  # refused before the run, not after it


def test_that_sim_no_plots_runs_without_the_report_extra_and_prints_plain_text(without, tmp_path: Path) -> None:
    out = tmp_path / "run"
    done = run(without(*REPORT), "sim", str(SMALL), "--out", str(out), "--no-plots")
    assert done.returncode == 0, done.stderr
    result = json.loads((out / "result.json").read_text())
    expected = simulate(load_scenario(SMALL)).figures[0]
    assert result["seeking_time_s"] == pytest.approx(expected.seeking_time_s, abs=1e-6)
    # (and no run.mcap: the mcap library is the report extra's)
    assert sorted(p.name for p in out.iterdir()) == ["result.json", "trajectory.csv", "trajectory_wide.csv"]
    assert f"reached the source in {expected.seeking_time_s:.2f} s" in done.stdout
    assert "[bold]" not in done.stdout and "┃" not in done.stdout  # markup dropped, plain columns
    assert "agent 1 min edge (m)" in done.stdout


def test_that_sim_without_numba_warns_and_gives_the_same_figures(without, tmp_path: Path) -> None:
    # given no sim extra: the kernels run interpreted, and the figures are the compiled ones
    out = tmp_path / "run"
    done = run(without(*SIM), "sim", str(SMALL), "--out", str(out), "--no-plots", "--set", "run.duration_s=5")
    assert done.returncode == 0, done.stderr
    assert "numba is not installed (the sim extra: pip install 'mass-fleet[sim]')" in done.stderr
    compiled = simulate(load_scenario(SMALL, ["run.duration_s=5"])).figures[0]
    result = json.loads((out / "result.json").read_text())
    assert result["formation_rms_error_m"]["final"] == round(compiled.formation_rms_final_m, 6)
    assert result["min_inter_agent_distance_m"] == round(compiled.min_inter_agent_distance_m, 6)


@pytest.mark.slow
def test_that_a_lockstep_fleet_flies_on_a_base_install_and_plots_afterwards(without, tmp_path: Path) -> None:
    # given every process of the fleet (supervisor, world, vehicles, companions) without any extra
    out = tmp_path / "fleet"
    flown = subprocess.run([sys.executable, "-m", "mass_fleet", "up", str(SMALL), "--clock", "lockstep", "--out", str(out)],
                           env=without(*REPORT, *SIM), cwd=REPO, capture_output=True, text=True, timeout=900)
    # then the run completes with the simulator's outcome, without plots, and says how to draw them
    assert flown.returncode == 0, flown.stderr[-3000:]
    result = json.loads((out / "result.json").read_text())
    expected = simulate(load_scenario(SMALL)).figures[0]
    assert result["reached"] and abs(result["seeking_time_s"] - expected.seeking_time_s) <= 0.01 * expected.seeking_time_s
    assert not any((out / name).exists() for name in PLOT_NAMES)
    assert f"mass-fleet plot {out}" in flown.stderr
    # when the plots are drawn afterwards, with the report extra
    drawn = subprocess.run([sys.executable, "-m", "mass_fleet", "plot", str(out)], cwd=REPO, capture_output=True,
                           text=True, timeout=300)
    assert drawn.returncode == 0, drawn.stderr
    assert all((out / name).stat().st_size > 10_000 for name in PLOT_NAMES)

