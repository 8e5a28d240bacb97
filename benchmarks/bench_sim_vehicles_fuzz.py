"""10^6 hostile MAVLink frames on demand (the CI test does 10^5), then every vehicle must fly.

    ./dev python benchmarks/bench_sim_vehicles_fuzz.py [--frames 1000000] [--vehicles 4] [--seed 1]
Reuses the CI test's sender and checks; prints throughput and the bad-input counters.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "tests", "sim_vehicles"))
from sv_helpers import MASK_VEL_YAW, Harness, airborne_offboard  # noqa: E402
from test_sv_fuzz import fuzz  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=1_000_000)
    ap.add_argument("--vehicles", type=int, default=4)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    h = Harness(args.vehicles)
    try:
        t0 = time.monotonic()
        sent = fuzz(h, args.frames, args.seed)
        dt = time.monotonic() - t0
        counters = h.ctl.call("state")["counters"]
        print(f"{sent} frames in {dt:.1f} s ({sent / dt:,.0f} frames/s); counters {counters}")
        sysids = list(range(1, args.vehicles + 1))
        for i in range(args.vehicles):
            airborne_offboard(h, i)
        for _ in range(30):
            for i, c in enumerate(h.clients):
                c.setpoint(MASK_VEL_YAW, vel=(0.0, 1.0, 0.0), target=i + 1)
            h.step(100_000, sysids)
        bad = {s: v for s, v in h.ctl.call("state")["vehicles"].items()
               if not (v["mode"] == "OFFBOARD" and abs(v["ve"] - 1.0) < 0.01)}
        print("all vehicles fly their setpoint" if not bad else f"FAILED: {bad}")
        if bad or counters.get("handler_errors", 0):
            sys.exit(1)
    finally:
        h.close()


if __name__ == "__main__":
    main()
