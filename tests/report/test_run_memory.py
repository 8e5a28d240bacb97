"""A recorded ``mass-fleet sim`` needs memory that does not grow with the run (issue 13, item 2):
the trajectory streams to its files a simulated second at a time, the plots are drawn from a
bounded number of samples. Before, a run's recording and every output were built whole in
memory: static.yaml flown 150 s peaked at 1 211 MiB, 15 s at 298 MiB (measured on commit 93600b3)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

SCENARIO = Path(__file__).resolve().parents[2] / "scenarios" / "static.yaml"
GROWTH_BOUND_MIB = 40.0
"""What the tenfold run may need beyond the short one: run.mcap's index (a few bytes per message
chunk) and the plots' larger share of their bounded samples. The whole-in-memory recording needed
about 7 MiB per simulated second of this scenario with its run.mcap."""


def _peak_rss_mib(duration_s: float, out: Path) -> float:
    """Peak resident memory of one ``mass-fleet sim`` child, all outputs on (its own rusage, by wait4)."""
    args = [sys.executable, "-m", "mass_fleet", "sim", str(SCENARIO), "--out", str(out),
            "--set", f"run.duration_s={duration_s}", "--set", "run.stop_at_capture=false"]
    with (out.parent / f"{out.name}.log").open("wb") as log:
        proc = subprocess.Popen(args, stdout=log, stderr=subprocess.STDOUT)
        _, status, usage = os.wait4(proc.pid, 0)
        proc.returncode = os.waitstatus_to_exitcode(status)
    assert proc.returncode == 0, (out.parent / f"{out.name}.log").read_text()
    return usage.ru_maxrss / 1024  # KiB on Linux


@pytest.mark.slow
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="ru_maxrss in KiB and os.wait4: Linux")
def test_that_a_run_ten_times_longer_needs_no_more_memory(tmp_path) -> None:
    # given the static scenario flown 15 s and 150 s past its capture, every output written
    short = _peak_rss_mib(15.0, tmp_path / "short")
    long = _peak_rss_mib(150.0, tmp_path / "long")
    # then the long run wrote ten times the samples (7 agents' rows each, at 100 Hz, t = 0 included)
    rows = [sum(1 for _ in (tmp_path / name / "trajectory.csv").open()) - 1 for name in ("short", "long")]
    assert rows == [7 * 1501, 7 * 15001]
    assert {p.name for p in (tmp_path / "long").iterdir()} == {
        "result.json", "trajectory.csv", "trajectory_wide.csv", "run.mcap", "trajectories.png", "distances.png"}
    # and it needed about the memory of the short one
    assert long - short < GROWTH_BOUND_MIB, f"peak RSS {short:.0f} MiB for 15 s, {long:.0f} MiB for 150 s"
