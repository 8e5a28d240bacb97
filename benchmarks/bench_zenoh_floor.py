"""The floor under a companion's tick: what one lockstep exchange over Zenoh costs a Python process.

    ./dev python benchmarks/bench_zenoh_floor.py [--rounds 2000] [--repeats 3] [--neighbours 3]

A lockstep companion's tick receives one state per neighbour and publishes its own state (its
tick is the vehicle's telemetry, its truth its own computation: docs/comms.md); until 955100d it
also received the world's tick and truth. This measures both exchanges side by side (``states``
and ``tick+truth+states``), and nothing else (no MAVLink, no law), in a subscriber process of its
own, CPU counted by the kernel for the whole process (its Zenoh threads included):

- ``bare``: raw zenoh-python callbacks that only count the samples, then one ``put``: the least
  any Python companion on zenoh-python pays, our code or not (the baseline);
- ``bare-kept``: the same, with each Zenoh thread's Python thread state kept between callbacks
  (:mod:`mass_fleet.comms.thread_state`), which a plain callback makes and frees per sample;
- ``endpoint``: our :class:`~mass_fleet.comms.endpoints.AgentEndpoint` over
  :class:`~mass_fleet.comms.zenoh_bus.ZenohBus`, decoding and checking every sample and waiting as
  the companion does (ZenohBus keeps the thread states);
- ``endpoint-unkept``: the endpoint with that keeping switched off, as it was before;
- ``fifo``: no Python on Zenoh's threads at all: each key's samples queue in a Zenoh FIFO channel
  (``zenoh.handlers.FifoChannel``) and the waiting thread takes them with a blocking ``recv()``
  per key, then puts: the floor under draining queues (no decoding, no timeout);
- ``endpoint-queued``: our endpoint with ``queued_states`` (what a lockstep companion runs): the
  states wait in FIFO channels and the barrier takes and decodes them on the waiting thread.

Both receive the same encoded bytes from this process (a router and a client session on a free
127.0.0.1 port, multicast scouting off), one round in flight at a time. It prints the CPU per
round of each, their ratio, and what the baseline alone allows on this machine: the lockstep
real-time factor of N companions at the scenario's rate, and the largest fleet held at 50 Hz, if
the companions did nothing but this exchange and had every core to themselves.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

import zenoh

from mass_fleet.comms import wire
from mass_fleet.comms.keys import FleetKeys
from mass_fleet.comms.messages import AgentState, ClockTick, Disc, Gaussian, WorldTruth
from mass_fleet.comms.zenoh_config import ZenohEndpoint, client_endpoint, free_tcp_endpoint, open_session

FLEET = "floor"
ME = 1
"""The measured companion is agent 1; its neighbours are 2 .. K + 1."""
PERIOD_S = 0.01


EXCHANGES = ("states", "tick+truth+states")
MODES = ("bare", "bare-kept", "endpoint-unkept", "endpoint", "fifo", "endpoint-queued")


def round_payloads(n: int, neighbours: int, exchange: str) -> list[tuple[str, bytes]]:
    """Round n's samples for the measured companion: (tick, truth,) one state per neighbour."""
    keys = FleetKeys(FLEET)
    t_s = n * PERIOD_S
    truth = WorldTruth(t_s, (60.0, 0.0), (Gaussian(1.0, 20.0, 20.0),), tuple(Disc(30.0, 4.0 * i, 2.0) for i in range(4)))
    out = [] if exchange == "states" else \
        [(keys.tick, wire.encode_tick(ClockTick(n, t_s, True, 10.0 + t_s))), (keys.truth, wire.encode_truth(truth))]
    for j in range(2, neighbours + 2):
        out.append((keys.state(j), wire.encode_state(state(j, n))))
    return out


def state(agent_id: int, n: int) -> AgentState:
    return AgentState(agent_id=agent_id, seq=n, tick=n, t_s=n * PERIOD_S, pos_m=(1.0 * agent_id, 2.0), vel_m_s=(0.1, 0.2),
                      psi=0.5, consensus_error=(0.0, 0.0), scale=1.0, phase=5)


# ---------------------------------------------------------------------------- the measured process

HELLO, HELLO_ACK = f"mass/{FLEET}/bench/hello", f"mass/{FLEET}/bench/hello_ack"
"""Declared after the measured subscriptions: once the driver hears back, the router has them all."""


def _rounds(session: zenoh.Session, wait_round: Callable[[int], None]) -> Callable[[int, int], float]:
    """``run(rounds, warmup)``: per round, ``wait_round(n)`` until round n's samples are in, then one
    put of our state; returns the CPU seconds of the rounds after the warm-up."""
    reply = session.declare_publisher(FleetKeys(FLEET).state(ME), express=True,
                                      congestion_control=zenoh.CongestionControl.BLOCK)
    payload = wire.encode_state(state(ME, 0))

    def run(rounds: int, warmup: int) -> float:
        start = 0.0
        for n in range(rounds + warmup):
            if n == warmup:
                start = time.process_time()
            wait_round(n)
            reply.put(payload)
        return time.process_time() - start

    return run


def subscribe_bare(session: zenoh.Session, keys: list[str], keep: bool) -> Callable[[int, int], float]:
    """Raw callbacks that only count samples; one put per complete round."""
    from mass_fleet.comms.thread_state import keep_thread_state

    cond = threading.Condition()
    seen = [0]

    def on_sample(_sample: zenoh.Sample) -> None:
        if keep:
            keep_thread_state()
        with cond:
            seen[0] += 1
            cond.notify()

    subs = [session.declare_subscriber(k, zenoh.handlers.Callback(on_sample, indirect=False)) for k in keys]

    def wait_round(n: int) -> None:
        with cond:
            if not cond.wait_for(lambda: seen[0] >= len(subs) * (n + 1), 10.0):
                sys.exit(f"bare: round {n} incomplete after 10 s")

    return _rounds(session, wait_round)


def subscribe_fifo(session: zenoh.Session, keys: list[str]) -> Callable[[int, int], float]:
    """A FIFO channel per key, drained by the waiting thread; one put per complete round."""
    subs = [session.declare_subscriber(k, zenoh.handlers.FifoChannel(64)) for k in keys]

    def wait_round(_n: int) -> None:
        for sub in subs:
            sub.recv()

    return _rounds(session, wait_round)


def subscribe_endpoint(session: zenoh.Session, neighbours: int, exchange: str, keep: bool,
                       queued: bool) -> Callable[[int, int], float]:
    """The companion's own endpoint: wait for every neighbour's tick-n state (and tick n and its truth)."""
    from mass_fleet.comms import zenoh_bus
    from mass_fleet.comms.zenoh_bus import ZenohBus

    if not keep:
        zenoh_bus.keep_thread_state = lambda: None  # type: ignore[assignment]

    clock = exchange != "states"
    endpoint = ZenohBus(session, owns_session=False).agent_endpoint(FLEET, ME, range(2, neighbours + 2), hook_on_states=False,
                                                                    truth=clock, queued_states=queued)

    def truth_of(n: int) -> bool:
        return not clock or endpoint.wait(
            lambda _s: (t := endpoint.latest_truth()) is not None and t.t_s >= n * PERIOD_S - 1e-9, 10.0)

    def run(rounds: int, warmup: int) -> float:
        if not endpoint.wait(lambda _s: len(endpoint.alive_neighbours()) == neighbours, 10.0):
            sys.exit(f"endpoint: only neighbours {sorted(endpoint.alive_neighbours())} alive after 10 s")
        start = 0.0
        for n in range(rounds + warmup):
            if n == warmup:
                start = time.process_time()
            if (clock and endpoint.wait_tick(n, 10.0) is None) or not truth_of(n) or endpoint.wait_neighbours_at(n, 10.0):
                sys.exit(f"endpoint: tick {n}, its truth or a neighbour's state missing after 10 s")
            endpoint.publish_state(state(ME, n))
        return time.process_time() - start

    return run


def run_subscriber(mode: str, connect: str, neighbours: int, rounds: int, warmup: int, exchange: str) -> None:
    session = open_session(client_endpoint(connect))
    try:
        keys = [k for k, _ in round_payloads(0, neighbours, exchange)]
        keep = not mode.endswith("-unkept") and mode != "bare"
        run = subscribe_bare(session, keys, keep) if mode.startswith("bare") else \
            subscribe_fifo(session, keys) if mode == "fifo" else \
            subscribe_endpoint(session, neighbours, exchange, keep, queued=mode == "endpoint-queued")
        hello_ack = session.declare_publisher(HELLO_ACK)
        session.declare_subscriber(HELLO, zenoh.handlers.Callback(lambda _s: hello_ack.put(b"1"), indirect=False))
        print(json.dumps({"cpu_s": run(rounds, warmup)}), flush=True)
    finally:
        session.close()  # type: ignore[no-untyped-call]


# ---------------------------------------------------------------------------- the driver

RUNTIMES = {"default": None, "rx1": "(rx: (worker_threads: 1))", "rx-on-app": "(rx: (handover: app))"}
"""Zenoh's thread pools in the subscriber process (``ZENOH_RUNTIME``, RON): by default its rx pool
has 2 threads; ``rx1`` gives it one; ``rx-on-app`` hands rx work to the app pool's single thread.
(Handing tx or acc to app as well deadlocked the session at its first rounds.)"""

OPTIONS = (("bare", "default"), ("bare-kept", "default"), ("bare-kept", "rx1"), ("bare-kept", "rx-on-app"),
           ("endpoint-unkept", "default"), ("endpoint", "default"), ("endpoint", "rx1"), ("endpoint", "rx-on-app"),
           ("fifo", "default"), ("fifo", "rx-on-app"), ("endpoint-queued", "rx-on-app"))
"""(subscriber, runtime) pairs measured, in this order, each ``--repeats`` times interleaved."""
BASELINE = ("bare", "default")
COMPANION = ("endpoint-queued", "rx-on-app")
"""What a lockstep companion runs (``mass-fleet agent`` hands rx to app: zenoh_config.ONE_LINK_RUNTIME)."""
REALTIME_COMPANION = ("endpoint", "rx-on-app")
"""What a realtime companion runs: called back, as it judges a state's age from its arrival."""


def drive(mode: str, runtime: str, connect: str, session: zenoh.Session, neighbours: int, rounds: int, warmup: int,
          exchange: str) -> tuple[float, float]:
    """Feed one subscriber process round by round; returns (its CPU us per round, rounds per wall s)."""
    acked, hello = threading.Semaphore(0), threading.Event()
    subs = [session.declare_subscriber(FleetKeys(FLEET).state(ME), zenoh.handlers.Callback(lambda _s: acked.release(), indirect=False)),
            session.declare_subscriber(HELLO_ACK, zenoh.handlers.Callback(lambda _s: hello.set(), indirect=False))]
    publishers = {k: session.declare_publisher(k, express=True, congestion_control=zenoh.CongestionControl.BLOCK)
                  for k, _ in round_payloads(0, neighbours, exchange)}
    tokens = [session.liveliness().declare_token(FleetKeys(FLEET).alive(j)) for j in range(2, neighbours + 2)]
    prepared = [round_payloads(n, neighbours, exchange) for n in range(rounds + warmup)]
    env = {k: v for k, v in os.environ.items() if k != "ZENOH_RUNTIME"}
    if RUNTIMES[runtime] is not None:
        env["ZENOH_RUNTIME"] = RUNTIMES[runtime]
    child = subprocess.Popen([sys.executable, __file__, "--subscriber", mode, "--connect", connect, "--neighbours",
                              str(neighbours), "--rounds", str(rounds), "--warmup", str(warmup), "--exchange", exchange],
                             stdout=subprocess.PIPE, text=True, env=env)
    try:
        deadline = time.monotonic() + 30.0
        while not hello.is_set():  # until the subscriber's declarations have reached the router
            if time.monotonic() > deadline or child.poll() is not None:
                sys.exit(f"{mode} subscriber did not come up")
            session.put(HELLO, b"?")
            hello.wait(0.1)
        t0 = time.perf_counter()
        for n in range(rounds + warmup):
            if n == warmup:
                t0 = time.perf_counter()
            for key, payload in prepared[n]:
                publishers[key].put(payload)
            if not acked.acquire(timeout=10.0):
                sys.exit(f"{mode} subscriber did not answer round {n}")
        wall = time.perf_counter() - t0
        out, _ = child.communicate(timeout=30)
        cpu_s = json.loads(out.strip().splitlines()[-1])["cpu_s"]
        return 1e6 * cpu_s / rounds, rounds / wall
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
        for sub in [*subs, *tokens]:
            sub.undeclare()  # type: ignore[no-untyped-call]
        for p in publishers.values():
            p.undeclare()  # type: ignore[no-untyped-call]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=2000)
    ap.add_argument("--warmup", type=int, default=200)
    ap.add_argument("--repeats", type=int, default=3, help="runs of each option, interleaved; the median is printed")
    ap.add_argument("--neighbours", type=int, default=3, help="states per round (static.yaml's agent 3 has 3)")
    ap.add_argument("--agents", type=int, default=7, help="companions for the real-time-factor bound")
    ap.add_argument("--rate-hz", type=float, default=100.0, help="lockstep control rate for that bound (static.yaml)")
    ap.add_argument("--exchange", choices=EXCHANGES, default="states",
                    help="states (what a companion receives now) or tick+truth+states (before 955100d)")
    ap.add_argument("--only", metavar="MODE,...", help="measure only these subscribers (and bare, the baseline, and "
                                                       "the companions' own)")
    ap.add_argument("--subscriber", choices=MODES, help=argparse.SUPPRESS)
    ap.add_argument("--connect", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.subscriber:
        run_subscriber(args.subscriber, args.connect, args.neighbours, args.rounds, args.warmup, args.exchange)
        return
    listen = free_tcp_endpoint()
    router = open_session(ZenohEndpoint(mode="router", listen=(listen,)))
    session = open_session(client_endpoint(listen))
    only = None if args.only is None else set(args.only.split(","))
    if only is not None and not only <= set(MODES):
        sys.exit(f"--only: unknown subscriber {sorted(only - set(MODES))}; choose from {', '.join(MODES)}")
    options = [o for o in OPTIONS if only is None or o[0] in only or o in (BASELINE, COMPANION, REALTIME_COMPANION)]
    runs: dict[tuple[str, str], list[tuple[float, float]]] = {option: [] for option in options}
    try:
        for _ in range(args.repeats):
            for mode, runtime in options:
                runs[(mode, runtime)].append(drive(mode, runtime, listen, session, args.neighbours, args.rounds,
                                                   args.warmup, args.exchange))
        # a hex fleet's inner agent, as a realtime companion takes its states (called back)
        hex_us = drive(*REALTIME_COMPANION, listen, session, 6, args.rounds, args.warmup, "states")[0]
    finally:
        session.close()  # type: ignore[no-untyped-call]
        router.close()  # type: ignore[no-untyped-call]
    cores = os.cpu_count() or 1
    median = {option: (statistics.median(c for c, _ in r), statistics.median(w for _, w in r)) for option, r in runs.items()}
    baseline = median[BASELINE][0]
    print(f"one lockstep exchange ({args.exchange}: {args.neighbours} neighbour states in, one state out), {args.rounds} rounds, "
          f"median of {args.repeats}, {cores} cores; ratios against bare/default in this run")
    for (mode, runtime), (cpu_us, rate) in median.items():
        print(f"  {mode:16s} {runtime:10s} {cpu_us:6.0f} us of CPU per round  ({cpu_us / baseline:4.2f}x)   {rate:6.0f} rounds/s")
    print(f"  {'/'.join(REALTIME_COMPANION)}, 6 neighbour states: {hex_us:5.0f} us of CPU per round")
    ours_us = median[COMPANION][0]
    rtf = cores / (args.agents * args.rate_hz * ours_us * 1e-6)
    print(f"a companion's exchange alone, with every core to the companions and nothing else to do, bounds:\n"
          f"  {args.agents} companions at {args.rate_hz:g} Hz in lockstep ({'/'.join(COMPANION)}) to a real-time factor of {rtf:.1f}\n"
          f"  a realtime fleet of 6-neighbour companions at 50 Hz ({'/'.join(REALTIME_COMPANION)}) to "
          f"{cores / (50 * hex_us * 1e-6):.0f} of them")


if __name__ == "__main__":
    main()
