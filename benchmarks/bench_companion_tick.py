"""A companion's control tick in process: how much of it is our Python, and how much the law.

    ./dev python benchmarks/bench_companion_tick.py [--ticks 3000] [--repeats 5] [--ticks-log] [--gap-ms 20 [--spin]]

One AgentNode (agent 2 of static_mapf: three neighbours) flies lockstep ticks on the in-memory bus
against a fake vehicle, so no socket, no Zenoh and no other process is in the figure: what is left
is the tick's own Python (sensors and truth, the state's encode and decode, the neighbours' table,
the law, the setpoint, with ``--ticks-log`` the per-tick CSV row). The three neighbours' states
are published in the same process each tick, and that cost is measured alone and taken off.
Baseline, in the same run: the law alone (``core.law.agent_tick``) on the same inputs. The kernels
run interpreted, as in a companion (``MASS_FLEET_JIT=0`` unless set). Each
figure is the best of ``--repeats`` (thread CPU time), the least a shared machine lets through.

``--gap-ms G`` also flies the ticks G ms apart, asleep in between as a realtime companion is (a
50 Hz companion sleeps most of its 20 ms), against the same ticks back to back: whether a tick
costs more after a sleep in a process of its own, with no fleet beside it. ``--spin`` flies them
G ms apart once more, the gap spent spinning on the clock instead of asleep: the same time passes,
but the core never goes idle, so what the sleep itself costs is the difference. Only the ticks'
own thread CPU time is counted in either.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from collections import Counter
from collections.abc import Callable
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))
os.environ.setdefault("MASS_FLEET_JIT", "0")  # the kernels interpreted, as `mass-fleet agent` runs them (core/jit.py)

import numpy as np

from mass_fleet.agent.neighbours import neighbour_data
from mass_fleet.agent.node import AgentConfig, AgentNode
from mass_fleet.agent.sensor import SimulatedSensors
from mass_fleet.comms.memory import InMemoryBus
from mass_fleet.comms.messages import AgentPhase, AgentState
from mass_fleet.config import load_scenario
from mass_fleet.core.law import AgentMemory, Perception, agent_tick
from mass_fleet.mavlink.vehicle import LocalPosition

ME = 2
NEIGHBOURS = (1, 3, 7)
PERIOD_S = 0.01


class Clock:
    def __init__(self) -> None:
        self.t_s = 100.0

    def __call__(self) -> float:
        return self.t_s


class Vehicle:
    """What a control tick asks of its vehicle client: a position, and somewhere to send."""

    def __init__(self) -> None:
        self.position = LocalPosition(12_000, 0.4, -0.3, -9.5, 0.2, 0.1, 0.0, received_s=100.0)
        self.heartbeat = self.quirks = self.signing = None
        self.counters: Counter[str] = Counter()
        self.sent = 0

    def fileno(self) -> int:
        return -1

    def poll(self) -> int:
        return 0

    def check_alive(self) -> None:
        pass

    def send_setpoint(self, *_args: object, **_kwargs: object) -> None:
        self.sent += 1

    def close(self) -> None:
        pass


def state(j: int, k: int) -> AgentState:
    return AgentState(agent_id=j, seq=k, tick=k, t_s=k * PERIOD_S, pos_m=(0.3 * j, 0.2), vel_m_s=(0.4, -0.2), psi=40.0,
                      consensus_error=(0.01, -0.02), scale=1.0, phase=int(AgentPhase.RUN))


def best_us(run, ticks: int, repeats: int, parts: dict[str, float] | None = None) -> tuple[float, dict[str, float]]:  # noqa: ANN001
    """Best of ``repeats`` of ``run(first_tick, ticks)``, in us of thread CPU a tick: the CPU time
    ``run`` returns, or (it returns None) all of its thread's; with the growth of ``parts`` (the
    node's CPU seconds per part of a tick) in that repeat, in us a tick."""
    best, best_parts = float("inf"), {}
    for r in range(repeats):
        before = dict(parts or {})
        t0 = time.thread_time()
        counted = run((r + 1) * 10 * ticks, ticks)
        used = time.thread_time() - t0 if counted is None else counted
        if used < best:
            best, best_parts = used, {k: 1e6 * (v - before[k]) / ticks for k, v in (parts or {}).items()}
    return 1e6 * best / ticks, best_parts


def by_part(parts: dict[str, float]) -> str:
    return "    by part: " + ", ".join(f"{k} {v:.1f}" for k, v in parts.items() if k != "inputs") + " us"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ticks", type=int, default=3000)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--ticks-log", action="store_true", help="also write the per-tick CSV row (as `up` does)")
    ap.add_argument("--gap-ms", type=float, default=None, help="also fly the ticks this far apart, asleep in between")
    ap.add_argument("--spin", action="store_true", help="with --gap-ms: also fly them that far apart spinning, not asleep")
    args = ap.parse_args()
    scenario = load_scenario(REPO / "scenarios" / "static_mapf.yaml", [])
    bus, clock = InMemoryBus(), Clock()
    folder = Path(tempfile.mkdtemp(prefix="bench-tick-"))
    config = AgentConfig(agent_id=ME, vehicle_url="udpin://127.0.0.1:9", clock="lockstep", spawn_m=(5.0, 0.0),
                         ticks_log=folder / "ticks.csv" if args.ticks_log else None)
    node = AgentNode(scenario, config, bus, "bench", clock=clock, vehicle=Vehicle())  # type: ignore[arg-type]
    others = {j: bus.agent_endpoint("bench", j, [ME]) for j in NEIGHBOURS}
    node.warm_up()

    def publish(k0: int, n: int) -> None:
        for k in range(k0, k0 + n):
            for j, endpoint in others.items():
                endpoint.publish_state(state(j, k))

    def ticks(k0: int, n: int) -> None:
        for k in range(k0, k0 + n):
            for j, endpoint in others.items():
                endpoint.publish_state(state(j, k))
            node._control(k * PERIOD_S, k, 12_000 + 10 * k)

    pos = np.array([5.4, -0.3])
    reading = SimulatedSensors(0, ME, scenario.fleet.agent_count, 0.0, True, None).read(node.truth.sample(1.0), pos)
    me = Perception(pos, np.array([0.2, 0.1]), reading.psi, reading.source_range_m, reading.obstacle_centres_m,
                    reading.obstacle_radii_m, reading.perceived)
    nbrs = neighbour_data(node.slots, node.slot_offsets, node.bus.snapshot(), 1.0, tick=100)

    def law(_k0: int, n: int) -> None:
        for _ in range(n):
            agent_tick(me, node.offset, nbrs, AgentMemory.zeros(), 1.0, node.params)

    def apart(gap) -> Callable[[int, int], float]:  # noqa: ANN001
        """Ticks with ``gap()`` before each; the CPU time of the companion's tick alone (not the
        neighbours' states published in process)."""
        def run(k0: int, n: int) -> float:
            cpu = 0.0
            for k in range(k0, k0 + n):
                gap()
                for j, endpoint in others.items():
                    endpoint.publish_state(state(j, k))
                t0 = time.thread_time()
                node._control(k * PERIOD_S, k, 12_000 + 10 * k)
                cpu += time.thread_time() - t0
            return cpu
        return run

    def asleep() -> None:
        time.sleep(args.gap_ms / 1e3)

    def spinning() -> None:
        end = time.perf_counter() + args.gap_ms / 1e3
        while time.perf_counter() < end:
            pass

    ticks(0, 200)  # warm: every path taken once
    law_us, _ = best_us(law, args.ticks, args.repeats)
    publish_us, _ = best_us(publish, args.ticks, args.repeats)
    tick_us, tick_parts = best_us(ticks, args.ticks, args.repeats, node.cpu)
    tick_us -= publish_us
    apart_ticks = max(1, min(args.ticks, int(10_000 / args.gap_ms))) if args.gap_ms else 0  # about 10 s a repeat
    apart_us, apart_parts = best_us(apart(asleep), apart_ticks, args.repeats, node.cpu) if args.gap_ms else (None, {})
    spun_us, spun_parts = best_us(apart(spinning), apart_ticks, args.repeats, node.cpu) if args.gap_ms and args.spin else (None, {})
    node.close()
    for endpoint in others.values():
        endpoint.close()
    print(f"agent {ME} of static_mapf ({len(NEIGHBOURS)} neighbours), lockstep on the in-memory bus, "
          f"best of {args.repeats} x {args.ticks} ticks{', with the tick log' if args.ticks_log else ''}:")
    print(f"  the law alone (baseline)          {law_us:7.1f} us a tick  (1.00x)")
    print(f"  the whole tick, our Python        {tick_us:7.1f} us a tick  ({tick_us / law_us:.2f}x)")
    print(f"  (three neighbour states published in process, taken off: {publish_us:.1f} us)")
    print(by_part(tick_parts))
    if apart_us is not None:
        print(f"  the whole tick, {args.gap_ms:g} ms apart, asleep {apart_us:7.1f} us a tick  "
              f"({apart_us / law_us:.2f}x; {apart_us / tick_us:.2f}x the ticks back to back)")
        print(by_part(apart_parts))
    if spun_us is not None:
        print(f"  the whole tick, {args.gap_ms:g} ms apart, spinning {spun_us:7.1f} us a tick  "
              f"({spun_us / law_us:.2f}x; {spun_us / tick_us:.2f}x the ticks back to back)")
        print(by_part(spun_parts))


if __name__ == "__main__":
    main()
