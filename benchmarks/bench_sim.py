"""Speed of the in-process simulator against the per-agent Python loop, measured in one run.

    ./dev python benchmarks/bench_sim.py [--seeds 1000] [--baseline-runs 1]

Prints seconds per run for the baseline (``baseline_loop.py``: one agent at a time,
``np.linalg.lstsq`` per agent per tick) and for the vectorised simulator, the ratio, the wall time
of a sweep and its runs per second against the baseline's, and the process's peak resident memory.
Kernels are compiled (or loaded from cache) before timing.
"""

from __future__ import annotations

import argparse
import resource
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from baseline_loop import run_baseline  # noqa: E402

from mass_fleet.config import load_scenario  # noqa: E402
from mass_fleet.sim.simulator import simulate  # noqa: E402


def best_of(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default=str(HERE.parent / "scenarios" / "static.yaml"))
    ap.add_argument("--seeds", type=int, default=1000)
    ap.add_argument("--baseline-runs", type=int, default=1)
    args = ap.parse_args()
    scenario = load_scenario(args.scenario)
    noisy = load_scenario(args.scenario, ["source.sensor_noise=0.01"])

    simulate(scenario)  # compile / load the kernels
    simulate(noisy, seeds=range(4))
    rss_before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024

    baseline = best_of(lambda: run_baseline(scenario), args.baseline_runs)
    base_result = run_baseline(scenario)
    ours_result = simulate(scenario).figures[0]
    assert abs(base_result["seeking_time_s"] - ours_result.seeking_time_s) < 1e-9, "baseline and simulator disagree"
    single = best_of(lambda: simulate(scenario), 5)
    t0 = time.perf_counter()
    sweep = simulate(noisy, seeds=range(args.seeds))
    sweep_s = time.perf_counter() - t0
    rss_after = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024

    base_rate = 1.0 / baseline
    sweep_rate = args.seeds / sweep_s
    reached = sum(f.reached for f in sweep.figures)
    print(f"scenario {scenario.name}: seeking time {ours_result.seeking_time_s:.2f} s (baseline agrees)")
    print(f"baseline (per-agent loop)   {baseline:8.3f} s per run")
    print(f"simulator, one run          {single:8.4f} s per run    x{baseline / single:7.1f} faster")
    print(f"simulator, {args.seeds}-seed sweep  {sweep_s:8.3f} s wall       {sweep_rate:7.1f} runs/s = "
          f"x{sweep_rate / base_rate:.0f} the baseline's runs/s ({reached}/{args.seeds} reached, noise 0.01)")
    print(f"peak resident memory        {rss_after:8.1f} MiB (before the timed runs {rss_before:.1f} MiB)")


if __name__ == "__main__":
    main()
