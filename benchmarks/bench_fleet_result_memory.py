"""Peak memory and time of writing a long fleet run's result against a short one's, in the same run.

    ./dev python benchmarks/bench_fleet_result_memory.py [--scenario scenarios/static.yaml] [--short 200] [--long 2000]

`mass-fleet up` ends by reading what its processes streamed to disk (the vehicles' physics-rate
truth.csv, each companion's ticks.csv, world.json) and writing result.json, the trajectory CSVs,
run.mcap and the plots from them (report/fleet_result.py). A fleet flies in real time, or in
lockstep at about real time, so this does not fly one for hours: it writes the logs such a run
leaves (every agent flying its formation north at 1 m/s, a tick row per agent per control
period, world.json), then times the result step in a fresh process for each, peak RSS from
its own ``wait4`` rusage. Memory flat in the run's length shows as a long / short ratio near 1.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
sys.path.insert(0, str(REPO))

from mass_fleet.agent.tick_log import FIXED_COLUMNS, age_column  # noqa: E402
from mass_fleet.config import build  # noqa: E402
from mass_fleet.config.loader import load_scenario  # noqa: E402

WRITE = """
import sys
from pathlib import Path
from mass_fleet.config import build
from mass_fleet.config.loader import load_scenario
from mass_fleet.report.fleet_result import write_fleet_outputs
scenario = load_scenario(Path(sys.argv[1]), ("run.stop_at_capture=false", f"run.duration_s={sys.argv[3]}"))
write_fleet_outputs(scenario, Path(sys.argv[2]), "lockstep", build.start_positions(scenario))
"""


def fake_run(scenario_file: Path, duration_s: float, out: Path) -> None:
    """The logs a lockstep fleet run of ``duration_s`` leaves in ``out``."""
    scenario = load_scenario(scenario_file, ("run.stop_at_capture=false", f"run.duration_s={duration_s:g}"))
    n, dt, period = scenario.fleet.agent_count, scenario.run.dt_s, scenario.run.control_period_s
    starts = np.asarray(build.start_positions(scenario))
    (out / "logs").mkdir(parents=True)
    release = 1.0
    steps = int(round((release + duration_s) / dt)) + 1
    with (out / "truth.csv").open("w") as fh:
        fh.write("t_s,sysid,n_m,e_m,d_m,vn_m_s,ve_m_s,vd_m_s\n")
        for first in range(0, steps, 20_000):
            k = np.arange(first, min(first + 20_000, steps))
            t = np.repeat(k * dt, n)
            flown = np.maximum(t - release, 0.0)
            rows = np.column_stack([t, np.tile(np.arange(1, n + 1), len(k)), flown, np.zeros_like(t),
                                    np.full_like(t, -scenario.fleet.altitude_m), (t >= release) * 1.0,
                                    np.zeros_like(t), np.zeros_like(t)])
            np.savetxt(fh, rows, fmt=["%.6f", "%d"] + ["%.6f"] * 6, delimiter=",")
    ticks = int(round(duration_s / period))
    (out / "world.json").write_text(json.dumps({
        "schema": "mass-fleet/world/1", "clock": "lockstep", "tick_period_s": period, "release_vehicle_time_s": release,
        "end_reason": "duration", "ticks": ticks, "end_t_s": duration_s, "end_vehicle_time_s": None,
        "scale": [[0.0, 1.0]]}))  # where agent 1's scale changed (world/conductor.py): never
    graph = build.scenario_graph(scenario)
    for i in range(n):
        neighbours = [j + 1 for j in graph.neighbours[i]]
        header = ",".join(FIXED_COLUMNS + tuple(age_column(j) for j in neighbours))
        with (out / "logs" / f"agent-{i + 1}.ticks.csv").open("w") as fh:
            fh.write(header + "\n")
            for first in range(0, ticks, 20_000):
                k = np.arange(first, min(first + 20_000, ticks))
                t = k * period
                north = starts[i, 0] + t
                lines = [f"{tk:.6f},{kk},run,{nk:.6f},{starts[i, 1]:.6f},1.000000,0.000000,0.000000,0.000000,"
                         f"1.000000,0.000000,1.000000,{len(neighbours)}" + ",0.000000" * len(neighbours) + "\n"
                         for tk, kk, nk in zip(t, k, north, strict=True)]
                fh.write("".join(lines))


def write_result(scenario: Path, out: Path, duration_s: float) -> dict[str, float]:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(REPO), os.environ.get("PYTHONPATH")]))}
    t0 = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-c", WRITE, str(scenario), str(out), f"{duration_s:g}"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env, cwd=REPO)
    assert proc.stderr is not None
    errors = proc.stderr.read()
    _, status, usage = os.wait4(proc.pid, 0)
    if os.waitstatus_to_exitcode(status) != 0:
        sys.exit(f"writing the result of {out} failed: {errors.decode(errors='replace')}")
    logs = sum(p.stat().st_size for p in [out / "truth.csv", *sorted((out / "logs").iterdir())]) / 1e6
    return {"rss_mib": usage.ru_maxrss / 1024, "wall_s": time.perf_counter() - t0,
            "cpu_s": usage.ru_utime + usage.ru_stime, "logs_mb": logs}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", type=Path, default=REPO / "scenarios" / "static.yaml")
    parser.add_argument("--short", type=float, default=200.0, help="the baseline run's duration, s")
    parser.add_argument("--long", type=float, default=2000.0, help="the long run's duration, s")
    args = parser.parse_args()
    rows = {}
    with tempfile.TemporaryDirectory(prefix="bench-fleet-result-") as tmp:
        for name, duration in (("short", args.short), ("long", args.long)):
            out = Path(tmp) / name
            fake_run(args.scenario, duration, out)
            rows[name] = r = write_result(args.scenario, out, duration)
            print(f"{name:5} {duration:8g} s of fleet run: peak RSS {r['rss_mib']:7.1f} MiB  wall {r['wall_s']:7.1f} s  "
                  f"CPU {r['cpu_s']:7.1f} s  logs read {r['logs_mb']:8.1f} MB", flush=True)
    s, lg = rows["short"], rows["long"]
    print(f"long / short ({args.long / args.short:g}x the duration): peak RSS {lg['rss_mib'] / s['rss_mib']:.2f}x  "
          f"CPU {lg['cpu_s'] / s['cpu_s']:.1f}x  logs {lg['logs_mb'] / s['logs_mb']:.1f}x")
    print(f"machine: {os.cpu_count()} CPUs, {os.uname().nodename}")


if __name__ == "__main__":
    main()
