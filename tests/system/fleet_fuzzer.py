"""An attacker outside a running fleet: hostile Zenoh payloads on its router, hostile MAVLink at its
companions' vehicle ports, paced by the leader's lockstep ticks so that all of it lands in flight.

Own module (test folders share one ``conftest`` name). Run it as a thread next to ``run_fleet``:
it finds the fleet through ``run.json`` in the run's out directory.
"""

from __future__ import annotations

import itertools
import json
import math
import random
import socket
import threading
import time
import traceback
from collections import Counter
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

from mass_fleet.comms.fuzz import HostileGenerator, Target
from mass_fleet.comms.keys import FleetKeys
from mass_fleet.comms.zenoh_bus import ZenohBus
from mass_fleet.comms.zenoh_config import client_endpoint
from mass_fleet.mavlink.link import MAX_DATAGRAM_BYTES
from sim_vehicles.fuzz import frames

COMPANION_TARGETS: tuple[Target, ...] = ("state", "tick")
"""The keys the companions read; ``status`` (read by the world and the supervisor) and ``truth``
(published for observers; a companion computes the truth itself) come on top."""
OTHER_TARGETS: tuple[Target, ...] = ("truth", "status")
PX4_LOITER = 0x03040000
WAIT_S = 120.0


class FleetFuzzer:
    """Publishes ``payloads`` hostile payloads on the keys companions read (plus as many again on the
    truth key and the target agent's status key) and ``datagrams_per_tick`` hostile MAVLink datagrams to every
    companion per leader tick, between leader ticks ``first_tick`` and ``last_tick``."""

    def __init__(self, *, payloads: int = 10_000, seed: int = 20240613, target_agent: int = 2,
                 first_tick: int = 20, last_tick: int = 620, datagrams_per_tick: int = 2) -> None:
        self.payloads = payloads
        self.seed = seed
        self.target_agent = target_agent
        self.first_tick = first_tick
        self.last_tick = last_tick
        self.datagrams_per_tick = datagrams_per_tick
        self.sent: Counter[tuple[str, str, str]] = Counter()
        """Zenoh payloads published, by (target, class, expected drop reason)."""
        self.skipped: Counter[str] = Counter()
        """Mutations not sent because they were valid forgeries (see mass_fleet.comms.fuzz)."""
        self.datagrams: Counter[int] = Counter()
        """Hostile MAVLink datagrams sent to each agent's companion (oversized ones included)."""
        self.oversized_datagrams: Counter[int] = Counter()
        self.mavlink_frames = 0
        self.done_at_tick: int | None = None
        """The leader's tick when the last payload had been published."""
        self.busy_s = 0.0
        """Wall seconds the attack spent sending (its waits for the leader's ticks left out)."""
        self.error: str | None = None
        self.stop = threading.Event()
        """Set when the run is over: the attack gives up at its next wait."""
        self._lock = threading.Lock()

    def __call__(self, out: Path) -> None:
        try:
            self._run(out)
        except Exception:  # noqa: BLE001 - reported to the test, which fails on it
            self.error = traceback.format_exc()

    def _run(self, out: Path) -> None:
        run = _wait_for_run_json(out, self.stop)
        keys = FleetKeys(run["fleet"])
        gen = HostileGenerator(self.seed, self.target_agent, (*COMPANION_TARGETS, *OTHER_TARGETS))
        with ZenohBus.open(client_endpoint(run["zenoh_endpoint"])) as bus:
            watch = bus.supervisor_endpoint(run["fleet"])

            def observe(target: Target):  # noqa: ANN202
                def seen(key: str, payload: bytes) -> None:
                    sender = keys.agent_id_of(key, target) if target in ("state", "status") else None
                    with self._lock:
                        gen.observe(target, payload, sender)
                return seen

            bus.subscribe(keys.all_states, observe("state"))
            bus.subscribe(keys.truth, observe("truth"))
            bus.subscribe(keys.tick, observe("tick"))
            bus.subscribe(keys.status(self.target_agent), observe("status"))
            key_of = {"state": keys.state(self.target_agent), "truth": keys.truth, "tick": keys.tick,
                      "status": keys.status(self.target_agent)}
            if not self._leader_at(watch, self.first_tick):
                raise TimeoutError(f"the leader never reached tick {self.first_tick}")
            with self._lock:
                if not gen.ready():
                    raise RuntimeError(f"no real state, truth and tick seen by tick {self.first_tick}")
            ports = {i: run["api_base_port"] + i - 1 for i in range(1, run["agent_count"] + 1)}
            mav = _MavlinkAttacker(self.seed, ports)
            share = len(COMPANION_TARGETS) / (len(COMPANION_TARGETS) + len(OTHER_TARGETS))  # the rest: truth, status
            per_tick = math.ceil(self.payloads / share / (self.last_tick - self.first_tick))
            tick = self.first_tick
            try:
                while sum(n for (t, _, _), n in self.sent.items() if t in COMPANION_TARGETS) < self.payloads:
                    if not self._leader_at(watch, tick):
                        raise TimeoutError(f"the leader stopped before tick {tick}")
                    began = time.monotonic()
                    for _ in range(per_tick):
                        with self._lock:
                            h = gen.draw()
                        bus.put(key_of[h.target], h.payload)
                        self.sent[(h.target, h.kind, h.reason)] += 1
                    for i in ports:
                        for _ in range(self.datagrams_per_tick):
                            oversized = mav.send(i)
                            self.datagrams[i] += 1
                            self.oversized_datagrams[i] += oversized
                    self.busy_s += time.monotonic() - began
                    tick += 1
            finally:
                self.mavlink_frames = mav.frames_sent
                mav.close()
            leader = watch.snapshot().get(1)
            self.done_at_tick = None if leader is None else leader.state.tick
            with self._lock:
                self.skipped = Counter(gen.skipped)

    def _leader_at(self, watch, tick: int) -> bool:  # noqa: ANN001
        """Wait (in slices, to notice ``stop``) until the leader's state of ``tick`` was published."""
        for _ in range(int(WAIT_S / 0.5)):
            if watch.wait(lambda w: (r := w.snapshot().get(1)) is not None and r.state.tick >= tick, 0.5):
                return True
            if self.stop.is_set():
                return False
        return False

    def expected_bus_drops(self, reads_target_state: bool) -> Counter[str]:
        """What a companion must have counted, by reason: tick payloads, plus the target agent's state
        payloads if it reads that key (truth payloads never reach it: it does not subscribe)."""
        wanted = {"tick"} | ({"state"} if reads_target_state else set())
        out: Counter[str] = Counter()
        for (target, _kind, reason), n in self.sent.items():
            if target in wanted:
                out[reason] += n
        return out


class _MavlinkAttacker:
    """One UDP socket on 127.0.0.1 sending hostile datagrams to each companion's vehicle port:
    sim_vehicles' fuzz frames (1-8 per datagram), and every tenth a CRC-valid frame forged with that
    companion's vehicle sysid (a HEARTBEAT in LOITER, which would end its run, or a position 500 m
    off), and every hundredth an oversized datagram."""

    def __init__(self, seed: int, ports: dict[int, int]) -> None:
        self.rng = random.Random(seed)
        self.ports = ports
        self.fuzz = frames(seed, sorted(ports))
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.count: Counter[int] = Counter()
        self.frames_sent = 0

    def send(self, agent_id: int) -> bool:
        """Send one datagram to ``agent_id``'s companion; True if it was an oversized one."""
        self.count[agent_id] += 1
        n = self.count[agent_id]
        rng = self.rng
        oversized = n % 100 == 0
        if oversized:
            data = rng.randbytes(rng.randint(MAX_DATAGRAM_BYTES + 1, 60_000))
        elif n % 10 == 0:
            codec = mavlink.MAVLink(None, srcSystem=agent_id, srcComponent=1)
            forged = (mavlink.MAVLink_heartbeat_message(2, 12, 29, PX4_LOITER, 4, 3) if rng.random() < 0.5 else
                      mavlink.MAVLink_local_position_ned_message(10**6, 500.0, 500.0, -5.0, 0.0, 0.0, 0.0))
            data = forged.pack(codec)
            self.frames_sent += 1
        else:
            chunk = list(itertools.islice(self.fuzz, rng.randint(1, 8)))
            data = b"".join(chunk)
            self.frames_sent += len(chunk)
        self.sock.sendto(data, ("127.0.0.1", self.ports[agent_id]))
        return oversized

    def close(self) -> None:
        self.sock.close()


def _wait_for_run_json(out: Path, stop: threading.Event) -> dict:  # type: ignore[type-arg]
    """run.json once it names the router (written by the supervisor as soon as its router is up)."""
    for _ in range(int(WAIT_S / 0.2)):
        try:
            run = json.loads((out / "run.json").read_text())
            if run.get("zenoh_endpoint") and run.get("api_base_port"):
                return run  # type: ignore[no-any-return]
        except (OSError, ValueError):
            pass
        if stop.wait(0.2):  # nothing to wait on but the file: poll it
            break
    raise TimeoutError(f"no run.json with a zenoh endpoint in {out}")
