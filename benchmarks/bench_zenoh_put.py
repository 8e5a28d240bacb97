"""What one Zenoh put costs the thread that calls it: back to back, and after a gap.

    ./dev python benchmarks/bench_zenoh_put.py [--puts 2000] [--repeats 3] [--gaps-ms 1,10]

A companion puts one state a tick, after its tick's inputs woke it, so Zenoh's tx thread (which
writes the put to the link) has been idle since the last tick. This publishes a state-sized
payload through a router on a free 127.0.0.1 port to a FIFO subscriber in the same process, with
a publisher declared as the companion's is (``CongestionControl.BLOCK``, ``express`` on and off),
and counts the caller's thread CPU around each put: back to back (the baseline, in the same run),
then with each gap between puts, once spun on the clock (the caller's core stays busy) and once
asleep. Beside it, the same for a UDP ``sendto`` to a thread blocked reading its socket: what the
kernel's own hand-over to a waiting thread costs, with no Zenoh in it. Best of ``--repeats``.
"""

from __future__ import annotations

import argparse
import socket
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

import zenoh

from mass_fleet.comms.zenoh_config import client_endpoint, free_tcp_endpoint, open_session, router_config, use_one_link_runtime

KEY = "bench/put"
PAYLOAD = bytes(72)
"""About an encoded AgentState."""


def spin(gap_s: float) -> None:
    end = time.perf_counter() + gap_s
    while time.perf_counter() < end:
        pass


def best_us(send: Callable[[], object], calls: int, repeats: int, gap: Callable[[], None] | None,
            after_repeat: Callable[[], None] = lambda: None) -> float:
    """Best of ``repeats``: the caller's thread CPU per ``send()``, ``gap()`` before each."""
    best = float("inf")
    for _ in range(repeats):
        used = 0.0
        for _ in range(calls):
            if gap is not None:
                gap()
            t0 = time.thread_time()
            send()
            used += time.thread_time() - t0
        after_repeat()
        best = min(best, used / calls)
    return 1e6 * best


def put_us(publisher: zenoh.Publisher, subscriber: zenoh.Subscriber, puts: int, repeats: int,
           gap: Callable[[], None] | None) -> float:
    def drain() -> None:  # each repeat starts with the queue empty
        while subscriber.try_recv() is not None:
            pass
    return best_us(lambda: publisher.put(PAYLOAD), puts, repeats, gap, drain)


def sendto_us(puts: int, repeats: int, gap: Callable[[], None] | None) -> float:
    """Best of ``repeats``: the caller's thread CPU per datagram sent to a thread blocked reading it."""
    reader = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    reader.bind(("127.0.0.1", 0))
    reader.settimeout(0.1)  # to see ``done``: a datagram may be dropped when the writer outruns it
    writer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    done = threading.Event()

    def read() -> None:
        while not done.is_set():
            try:
                reader.recv(256)
            except TimeoutError:
                pass

    thread = threading.Thread(target=read, name="bench reader")
    thread.start()
    address = reader.getsockname()
    try:
        return best_us(lambda: writer.sendto(PAYLOAD, address), puts, repeats, gap)
    finally:
        done.set()
        thread.join()
        reader.close()
        writer.close()


def print_gaps(label: str, measure: Callable[[int, Callable[[], None] | None], float], puts: int,
               gaps_s: list[float]) -> None:
    base = measure(puts, None)
    print(f"  {label} back to back (baseline) {base:7.1f} us  (1.00x)")
    for gap_s in gaps_s:
        few = max(50, min(puts, int(3.0 / gap_s)))  # about 3 s a repeat
        spun = measure(few, lambda g=gap_s: spin(g))
        slept = measure(few, lambda g=gap_s: time.sleep(g))
        print(f"  {label} {1e3 * gap_s:g} ms apart, spun   {spun:7.1f} us  ({spun / base:.2f}x)")
        print(f"  {label} {1e3 * gap_s:g} ms apart, asleep {slept:7.1f} us  ({slept / base:.2f}x)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--puts", type=int, default=2000)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--gaps-ms", default="1,10", help="comma-separated gaps between puts, in ms")
    args = ap.parse_args()
    gaps_s = [float(g) / 1e3 for g in args.gaps_ms.split(",")]
    use_one_link_runtime()  # as `mass-fleet agent` runs
    endpoint = free_tcp_endpoint()
    router = zenoh.open(router_config([endpoint]))
    subscribing = open_session(client_endpoint(endpoint))
    publishing = open_session(client_endpoint(endpoint))
    subscriber = subscribing.declare_subscriber(KEY, zenoh.handlers.FifoChannel(100_000))
    try:
        print(f"one {len(PAYLOAD)}-byte put through a router on {endpoint}, the caller's thread CPU, best of {args.repeats}:")
        for express in (True, False):
            publisher = publishing.declare_publisher(KEY, congestion_control=zenoh.CongestionControl.BLOCK, express=express)
            publisher.put(PAYLOAD)
            while subscriber.recv() is None:  # the route is up: the first put arrived
                pass
            print_gaps(f"put, express {'on ' if express else 'off'}",
                       lambda n, gap, p=publisher: put_us(p, subscriber, n, args.repeats, gap), args.puts, gaps_s)
            publisher.undeclare()
        print_gaps("sendto, no Zenoh  ", lambda n, gap: sendto_us(n, args.repeats, gap), args.puts, gaps_s)
    finally:
        subscriber.undeclare()
        for session in (publishing, subscribing, router):
            session.close()


if __name__ == "__main__":
    main()
