"""What starting a fleet costs: companions forked warm (launch/warm_start.py) against exec'd.

    ./dev python benchmarks/bench_bring_up.py [--scenario scenarios/static_mapf.yaml] [--repeats 3]

Runs ``mass-fleet up SCENARIO --clock lockstep`` for a short flight, alternately with
``MASS_FLEET_WARM_START=0`` (every companion exec'd: the baseline) and with the warm starter,
``--repeats`` times each, and prints the medians and their ratios: the CPU of the whole process
tree (``getrusage`` of the reaped children: up, its router, the vehicles, the world, the starter
and the companions), the wall time from ``up``'s start to the release, the whole ``up`` wall time,
and the companions' memory while they fly (the sum of their RSS, and of their PSS, which counts a
page shared by n processes as 1/n in each: what the fleet really takes).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from datetime import datetime
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent


def _kib(pid: int, field: str) -> int:
    try:
        for line in Path(f"/proc/{pid}/smaps_rollup").read_text().splitlines():
            if line.startswith(field + ":"):
                return int(line.split()[1])
    except (OSError, ValueError):
        pass
    return 0


def sample_memory(out: Path, stop: threading.Event, peak: dict[str, int]) -> None:
    """Every 0.25 s, the companions' summed RSS and PSS (KiB); the largest sums kept."""
    while not stop.wait(0.25):
        try:
            run = json.loads((out / "run.json").read_text())
        except (OSError, ValueError):
            continue
        pids = [p["pid"] for p in run.get("processes", []) if p.get("role") == "agent" and p.get("exit_code") is None]
        if pids:
            for field in ("Rss", "Pss"):
                peak[field] = max(peak.get(field, 0), sum(_kib(pid, field) for pid in pids))


def one_run(scenario: Path, duration_s: float, warm: bool) -> dict[str, float]:
    out = Path(tempfile.mkdtemp(prefix="bench-bring-up-")) / "run"
    env = {**os.environ, "MASS_FLEET_WARM_START": "1" if warm else "0"}
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    stop, peak = threading.Event(), {}
    sampler = threading.Thread(target=sample_memory, args=(out, stop, peak), daemon=True)
    sampler.start()
    t0 = time.time()
    subprocess.run([sys.executable, "-m", "mass_fleet.cli", "up", str(scenario), "--clock", "lockstep",
                    "--no-mcap", "--set", f"run.duration_s={duration_s}", "--out", str(out)],
                   env=env, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=REPO)
    wall = time.time() - t0
    stop.set()
    sampler.join()
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    run = json.loads((out / "run.json").read_text())
    world = json.loads((out / "world.json").read_text())
    started = datetime.fromisoformat(run["started_at"]).timestamp()
    forked = sum(1 for p in run["processes"] if p.get("warm"))
    return {"cpu_s": (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime),
            "to_release_s": world["release_wall_time_s"] - started, "wall_s": wall, "forked": forked,
            "rss_mib": peak.get("Rss", 0) / 1024, "pss_mib": peak.get("Pss", 0) / 1024}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", type=Path, default=REPO / "scenarios" / "static_mapf.yaml")
    ap.add_argument("--duration", type=float, default=3.0, help="sim seconds flown after the release")
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    runs: dict[bool, list[dict[str, float]]] = {False: [], True: []}
    for _ in range(args.repeats):
        for warm in (False, True):
            runs[warm].append(one_run(args.scenario.resolve(), args.duration, warm))
    exec_ = {k: statistics.median(r[k] for r in runs[False]) for k in runs[False][0]}
    warm = {k: statistics.median(r[k] for r in runs[True]) for k in runs[True][0]}
    print(f"{args.scenario.name}, lockstep, {args.duration:g} s flown, median of {args.repeats} runs each, alternating:")
    print(f"  {'':34s} {'exec (baseline)':>16s} {'warm start':>12s} {'ratio':>7s}")
    rows = [("CPU of the whole run (s)", "cpu_s"), ("up's start to the release (s)", "to_release_s"),
            ("whole up wall time (s)", "wall_s"), ("companions' RSS, summed (MiB)", "rss_mib"),
            ("companions' PSS, summed (MiB)", "pss_mib")]
    for label, key in rows:
        ratio = warm[key] / exec_[key] if exec_[key] else float("nan")
        print(f"  {label:34s} {exec_[key]:16.2f} {warm[key]:12.2f} {ratio:7.2f}")
    print(f"  processes forked warm (companions and the world): {warm['forked']:.0f} (baseline {exec_['forked']:.0f})")


if __name__ == "__main__":
    main()
