"""How many vehicles one sim-vehicles process holds at 250 Hz physics with default telemetry.

Run on demand (not a timed test):  ./dev python benchmarks/bench_sim_vehicles.py [--seconds 4] [--gcs]
For each fleet size N the realtime loop runs for a few seconds; a tick started more than one
physics period after its deadline counts as late ("missed"). Prints CPU per vehicle and ratios
against the 1-vehicle baseline measured in the same run. Telemetry goes to ports nobody listens
on (the kernel still carries every datagram), PX4 ONBOARD rates on the API link (~300 msg/s).
"""

from __future__ import annotations

import argparse
import threading
import time

from sim_vehicles.server import FleetServer, ServerConfig


def measure(n: int, seconds: float, gcs: bool) -> dict[str, float]:
    cfg = ServerConfig(count=n, api_port=47000, api_bind_port=0, gcs_port=47999 if gcs else 0,
                       gcs_bind_port=0, control_port=None)
    srv = FleetServer(cfg)
    timer = threading.Timer(seconds, srv.stop)
    cpu0, wall0 = time.process_time(), time.monotonic()
    timer.start()
    srv.run()
    cpu, wall = time.process_time() - cpu0, time.monotonic() - wall0
    ticks, late = srv.stats["ticks"], srv.stats["late_ticks"]
    sent = sum(v.counters["tx_socket_errors"] for v in srv.vehicles)
    return {"n": n, "ticks": ticks, "late": late, "late_frac": late / max(ticks, 1),
            "rtf": ticks * srv.period_us / 1e6 / wall, "cpu_frac": cpu / wall,
            "cpu_per_vehicle_pct": 100 * cpu / wall / n, "tx_errors": sent}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=4.0)
    ap.add_argument("--gcs", action="store_true", help="also stream the GCS link (PX4 NORMAL rates)")
    ap.add_argument("--sizes", default="1,16,32,48,64,80,96,128,160")
    args = ap.parse_args()
    rows = []
    for n in (int(x) for x in args.sizes.split(",")):
        row = measure(n, args.seconds, args.gcs)
        rows.append(row)
        base = rows[0]
        print(f"N={n:4d}  ticks={row['ticks']:6d}  late={row['late']:5d} ({100 * row['late_frac']:5.2f} %)  "
              f"RTF={row['rtf']:.3f}  CPU={100 * row['cpu_frac']:5.1f} %  CPU/vehicle={row['cpu_per_vehicle_pct']:.3f} %"
              f"  (x{row['cpu_frac'] / max(base['cpu_frac'], 1e-9):.1f} CPU of N=1)", flush=True)
        if row["late_frac"] > 0.01 or row["rtf"] < 0.99:
            break
    held = [r["n"] for r in rows if r["late_frac"] <= 0.01 and r["rtf"] >= 0.99]
    print(f"held at 250 Hz without missing >1 % of ticks: {max(held) if held else 0} vehicles")


if __name__ == "__main__":
    main()
