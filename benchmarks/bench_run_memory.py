"""Peak memory and time of a long ``mass-fleet sim`` against a short one measured in the same run.

    ./dev python benchmarks/bench_run_memory.py [--scenario scenarios/static.yaml] [--short 200] [--long 20000]
        [-- SIM OPTIONS...]

Both runs fly the scenario for the given durations without stopping at the capture
(``--set run.stop_at_capture=false``), every output written unless SIM OPTIONS say otherwise
(``-- --record-rate 10``, ``-- --no-mcap``). Each is a fresh process; its peak resident memory
and CPU time (user + system) are its own ``wait4`` rusage. Printed: for each run the peak RSS,
the wall and CPU time, the size of its folder; then long / short ratios. Memory flat in the run's
length shows as a ratio near 1 while the time and the files grow with the duration. A first,
untimed 1 s run loads (or compiles) the kernels.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parent


def run_sim(scenario: str, duration_s: float, out: Path, extra: list[str]) -> dict[str, float]:
    """Peak RSS (MiB), wall and CPU seconds and folder size (MB) of one ``mass-fleet sim``."""
    argv = [sys.executable, "-m", "mass_fleet", "sim", scenario, "--out", str(out), "--set",
            f"run.duration_s={duration_s:g}", "--set", "run.stop_at_capture=false", *extra]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(REPO), os.environ.get("PYTHONPATH")]))}
    t0 = time.perf_counter()
    proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env, cwd=REPO)
    assert proc.stderr is not None
    errors = proc.stderr.read()
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode != 0:
        sys.exit(f"{' '.join(argv)} failed ({proc.returncode}): {errors.decode(errors='replace')}")
    size = sum(p.stat().st_size for p in out.iterdir()) / 1e6
    return {"rss_mib": usage.ru_maxrss / 1024, "wall_s": wall, "cpu_s": usage.ru_utime + usage.ru_stime, "files_mb": size}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="scenarios/static.yaml")
    parser.add_argument("--short", type=float, default=200.0, help="the baseline's duration, s")
    parser.add_argument("--long", type=float, default=20000.0, help="the long run's duration, s")
    parser.add_argument("sim_options", nargs="*", help="passed to both `mass-fleet sim` runs (after --)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench-run-memory-") as tmp:
        run_sim(args.scenario, 1.0, Path(tmp) / "warm", args.sim_options)
        rows = {}
        for name, duration in (("short", args.short), ("long", args.long)):
            rows[name] = run_sim(args.scenario, duration, Path(tmp) / name, args.sim_options)
            r = rows[name]
            print(f"{name:5} {duration:8g} s simulated: peak RSS {r['rss_mib']:7.1f} MiB  wall {r['wall_s']:8.1f} s  "
                  f"CPU {r['cpu_s']:8.1f} s  files {r['files_mb']:9.1f} MB", flush=True)
    s, lg = rows["short"], rows["long"]
    print(f"long / short ({args.long / args.short:g}x the duration): peak RSS {lg['rss_mib'] / s['rss_mib']:.2f}x  "
          f"CPU {lg['cpu_s'] / s['cpu_s']:.1f}x  wall {lg['wall_s'] / s['wall_s']:.1f}x  files {lg['files_mb'] / s['files_mb']:.1f}x")
    print(f"options: {' '.join(args.sim_options) or '(defaults: every output)'}; machine: {os.cpu_count()} CPUs, "
          f"{os.uname().nodename}")


if __name__ == "__main__":
    main()
