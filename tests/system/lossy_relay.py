"""A lossy, jittery UDP relay between each vehicle and its companion: a bad radio link in a test.

Relay i binds ``127.0.0.1:vehicle_port_i`` (where vehicle i sends its API link) and forwards each
datagram to the companion at ``127.0.0.1:companion_port_i`` from a socket of its own; the
companion's answers go back to the vehicle's last address. Every datagram, either way, is dropped
with probability ``loss`` and otherwise delayed by a uniform ``0..jitter_s`` (so some arrive out
of order), from a seeded generator. One thread; stops on :meth:`close`.
"""

from __future__ import annotations

import heapq
import random
import selectors
import socket
import threading
import time
from dataclasses import dataclass, field


@dataclass
class _Pair:
    vehicle_side: socket.socket
    companion_side: socket.socket
    companion: tuple[str, int]
    vehicle: tuple[str, int] | None = None


@dataclass
class RelayCounts:
    forwarded: int = 0
    dropped: int = 0
    per_direction: dict[str, int] = field(default_factory=lambda: {"to_companion": 0, "to_vehicle": 0})


class LossyRelay:
    def __init__(self, vehicle_ports: list[int], companion_ports: list[int], *, loss: float, jitter_s: float,
                 seed: int = 0) -> None:
        self.loss, self.jitter_s = loss, jitter_s
        self.rng = random.Random(seed)
        self.counts = RelayCounts()
        self.selector = selectors.DefaultSelector()
        self.pairs: list[_Pair] = []
        for vp, cp in zip(vehicle_ports, companion_ports, strict=True):
            v = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            v.bind(("127.0.0.1", vp))
            c = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            c.bind(("127.0.0.1", 0))
            pair = _Pair(v, c, ("127.0.0.1", cp))
            self.pairs.append(pair)
            self.selector.register(v, selectors.EVENT_READ, (pair, "to_companion"))
            self.selector.register(c, selectors.EVENT_READ, (pair, "to_vehicle"))
        self.queue: list[tuple[float, int, socket.socket, bytes, tuple[str, int]]] = []
        self._n = 0
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._run, name="lossy-relay", daemon=True)
        self.thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            now = time.monotonic()
            while self.queue and self.queue[0][0] <= now:
                _, _, sock, data, dest = heapq.heappop(self.queue)
                try:
                    sock.sendto(data, dest)
                except OSError:
                    pass
            timeout = 0.05 if not self.queue else max(0.0, self.queue[0][0] - now)
            for key, _ in self.selector.select(min(timeout, 0.05)):
                pair, direction = key.data
                try:
                    data, source = key.fileobj.recvfrom(65536)  # type: ignore[union-attr]
                except OSError:
                    continue
                if direction == "to_companion":
                    pair.vehicle = source
                    out, dest = pair.companion_side, pair.companion
                elif pair.vehicle is not None:
                    out, dest = pair.vehicle_side, pair.vehicle
                else:
                    continue
                if self.rng.random() < self.loss:
                    self.counts.dropped += 1
                    continue
                self.counts.forwarded += 1
                self.counts.per_direction[direction] += 1
                self._n += 1
                heapq.heappush(self.queue, (time.monotonic() + self.rng.uniform(0.0, self.jitter_s), self._n, out, data, dest))

    def close(self) -> None:
        self._stop.set()
        self.thread.join(5)
        for pair in self.pairs:
            pair.vehicle_side.close()
            pair.companion_side.close()
        self.selector.close()

    def __enter__(self) -> LossyRelay:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
