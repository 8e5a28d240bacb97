"""The fleet's speed: lockstep real-time factor, per-companion latency, CPU and memory.

    ./dev python benchmarks/bench_fleet.py [--scenario scenarios/static.yaml] [--duration 20]
        [--clock lockstep|realtime] [--set KEY=VALUE ...] [--rt-priority N]

Runs `mass-fleet up` once and prints, from its world.json and the companions' logs: the real-time
factor (sim seconds per wall second; 1.0 = real time) beside the in-process simulator's on the
same scenario measured in the same run, each companion's sample-to-setpoint latency p50/p99 and
missed control ticks, each process's resident memory (sampled from /proc while it flies), and
the companions' CPU per tick by thread (the control loop against Zenoh's thread pools), and the
control thread's by part of the tick, as each companion counts it over the run's ticks (waiting
for the tick's inputs; sensing and publishing its state; waiting for and tabling the neighbours';
the law and the setpoint; the tick log's row).
"""

from __future__ import annotations

import argparse
import ast
import json
import os
import re
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent


TICKS_PER_S = os.sysconf("SC_CLK_TCK")


def thread_cpu_s(pid: int) -> dict[str, float]:
    """CPU seconds so far of each of a process's threads, summed by name without its pool index
    (``rx-0`` and ``rx-1`` are ``rx``; the interpreter's main thread is ``main``)."""
    by_name: dict[str, float] = {}
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            name = (task / "comm").read_text().strip()
            fields = (task / "stat").read_text().rpartition(")")[2].split()
        except OSError:
            continue
        name = "main" if task.name == str(pid) else re.sub(r"-\d+$", "", name)
        by_name[name] = by_name.get(name, 0.0) + (int(fields[11]) + int(fields[12])) / TICKS_PER_S
    return by_name


def sample_processes(out: Path, up_pid: int, stop: threading.Event, peak: dict[str, int],
                     cpu: dict[str, list[tuple[float, float]]], threads: dict[str, list[tuple[float, dict[str, float]]]]) -> None:
    """Every 0.5 s, each child's resident memory (peak kept), (wall time, CPU seconds so far) and
    its threads' CPU by name; ``up`` itself (it hosts the Zenoh router) as ``up``."""
    while not stop.wait(0.5):
        try:
            run = json.loads((out / "run.json").read_text())
        except (OSError, ValueError):
            run = {}
        for name, pid in [("up", up_pid), *((p.get("name"), p.get("pid")) for p in run.get("processes", []))]:
            try:
                status = Path(f"/proc/{pid}/status").read_text()
                stat = Path(f"/proc/{pid}/stat").read_text()
                by_thread = thread_cpu_s(pid)
            except (OSError, KeyError, TypeError):
                continue
            m = re.search(r"VmRSS:\s+(\d+) kB", status)
            if m:
                peak[name] = max(peak.get(name, 0), int(m.group(1)))
            fields = stat.rpartition(")")[2].split()  # after "(comm)": state is field 3, utime 14, stime 15
            now = time.time()
            cpu.setdefault(name, []).append((now, (int(fields[11]) + int(fields[12])) / TICKS_PER_S))
            threads.setdefault(name, []).append((now, by_thread))


def threads_between(series: list[tuple[float, dict[str, float]]], t0: float, t1: float) -> dict[str, float]:
    """CPU seconds each thread group used between wall times t0 and t1 (nearest samples)."""
    if len(series) < 2:
        return {}
    first = min(series, key=lambda s: abs(s[0] - t0))[1]
    last = min(series, key=lambda s: abs(s[0] - t1))[1]
    return {name: used - first.get(name, 0.0) for name, used in last.items()}


def cpu_between(series: list[tuple[float, float]], t0: float, t1: float) -> float:
    """CPU seconds a process used between wall times t0 and t1 (interpolated between samples)."""
    if len(series) < 2:
        return 0.0
    times, used = zip(*series, strict=True)
    return float(np.interp(t1, times, used) - np.interp(t0, times, used))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default=str(REPO / "scenarios" / "static.yaml"))
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--clock", default="lockstep", choices=["lockstep", "realtime"])
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="a scenario override, as for mass-fleet up (e.g. run.control_rate_hz=50)")
    ap.add_argument("--rt-priority", type=int, default=0,
                    help="the companions' SCHED_FIFO priority in realtime flight (up --rt-priority; 0 = off)")
    args = ap.parse_args()
    sys.path.insert(0, str(REPO))
    from mass_fleet.config import load_scenario
    from mass_fleet.sim.simulator import simulate

    overrides = [f"run.duration_s={args.duration}", "run.stop_at_capture=false", *args.set]
    scenario = load_scenario(args.scenario, overrides)
    simulate(scenario)
    t0 = time.perf_counter()
    simulate(scenario)
    sim_rtf = args.duration / (time.perf_counter() - t0)

    out = Path(tempfile.mkdtemp(prefix="bench-fleet-")) / "run"
    stop, peak, cpu, threads = threading.Event(), {}, {}, {}
    t0 = time.perf_counter()
    up = subprocess.Popen([sys.executable, "-m", "mass_fleet", "up", args.scenario, "--clock", args.clock, "--out", str(out),
                           *(["--rt-priority", str(args.rt_priority)] if args.rt_priority else []),
                           *[x for o in overrides for x in ("--set", o)]], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                          text=True, cwd=REPO)
    sampler = threading.Thread(target=sample_processes, args=(out, up.pid, stop, peak, cpu, threads), daemon=True)
    sampler.start()
    _, stderr = up.communicate()
    total = time.perf_counter() - t0
    stop.set()
    if up.returncode != 0:
        sys.exit(f"mass-fleet up failed:\n{stderr[-3000:]}")
    world = json.loads((out / "world.json").read_text())
    rtf = world["end_t_s"] / world["wall_s"]
    print(f"scenario {scenario.name}, {scenario.fleet.agent_count} agents, {scenario.run.control_rate_hz:g} Hz, "
          f"{args.duration:g} s of sim time, clock {args.clock}")
    print(f"fleet real-time factor      {rtf:8.2f}   (world: {world.get('time_per_tick_ms', {})} ms per tick)")
    print(f"in-process simulator        {sim_rtf:8.0f}   (fleet = 1/{sim_rtf / rtf:.0f} of it)")
    print(f"whole `up` wall time        {total:8.1f} s (bring-up and landing included)")
    if world.get("end_vehicle_time_s") is not None:  # realtime over sim-vehicles: did the physics keep up?
        flown = world["end_vehicle_time_s"] - world["release_vehicle_time_s"]
        print(f"vehicles' clock             {flown / world['wall_s']:8.2f}   of real time ({flown:.1f} s flown in "
              f"{world['wall_s']:.1f} s; below 1 the simulator fell behind, and the fleet with it)")
    t0 = world["release_wall_time_s"]  # CPU while the law flies: release to the end of the run
    cpu_s = {name: cpu_between(series, t0, t0 + world["wall_s"]) for name, series in cpu.items()}
    control_parts: list[dict[str, float]] = []
    for log in sorted((out / "logs").glob("agent-*.log")):
        text = log.read_text()
        if parts := re.search(r"control thread CPU ms per tick: (\{.*\})", text):
            control_parts.append(ast.literal_eval(parts.group(1)))
        m = re.search(r"\((\d+) with missing neighbours, (\d+) missed, \d+ on stale telemetry\); sample-to-setpoint ms p50 ([\d.]+) p99 ([\d.]+)",
                      text)
        if m:
            print(f"{log.stem:10s} missed ticks {m.group(2):>4s}   sample-to-setpoint p50 {m.group(3)} ms  p99 {m.group(4)} ms"
                  f"   peak RSS {peak.get(log.stem, 0) / 1024:.0f} MiB")
    for name in ("sim-vehicles", "world"):
        print(f"{name:12s} peak RSS {peak.get(name, 0) / 1024:.0f} MiB")
    agents = [v for k, v in cpu_s.items() if k.startswith("agent-")]
    if agents:
        per_tick_ms = 1e3 * sum(agents) / len(agents) / world["ticks"]
        print(f"CPU from release to the end ({world['wall_s']:.1f} s of wall time, {world['ticks']} ticks):")
        print(f"  per companion per control tick {per_tick_ms:.2f} ms; companions {sum(agents):.1f} s, "
              + ", ".join(f"{k} {v:.1f} s" for k, v in cpu_s.items() if not k.startswith("agent-"))
              + " (up hosts the Zenoh router)")
        by_thread: dict[str, float] = {}
        for name, series in threads.items():
            if name.startswith("agent-"):
                for thread, used in threads_between(series, t0, t0 + world["wall_s"]).items():
                    by_thread[thread] = by_thread.get(thread, 0.0) + used
        per_agent_tick_ms = {k: 1e3 * v / len(agents) / world["ticks"] for k, v in sorted(by_thread.items(), key=lambda kv: -kv[1])}
        print("  a companion's tick by thread (main = the control loop; rx, tx, app, acc, net = Zenoh's pools): "
              + ", ".join(f"{k} {v:.2f} ms" for k, v in per_agent_tick_ms.items() if v >= 0.005))
    if control_parts:  # each companion counts its own, over the run's ticks
        mean = {k: sum(p.get(k, 0.0) for p in control_parts) / len(control_parts) for k in control_parts[0]}
        print("  the control thread's tick by part (the companions' own count, mean): "
              + ", ".join(f"{k} {v:.3f} ms" for k, v in mean.items()))
    print(f"output kept in {out}")


if __name__ == "__main__":
    main()
