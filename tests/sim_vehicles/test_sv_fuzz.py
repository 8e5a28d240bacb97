"""100 000 hostile frames over UDP, then every vehicle must still fly a setpoint (CI-sized fuzz)."""

from __future__ import annotations

import itertools
import socket

import pytest
from pymavlink.dialects.v20 import common as mavlink
from sv_helpers import MASK_VEL_YAW, Harness, MavClient, airborne_offboard

from sim_vehicles.fuzz import frames

pytestmark = [pytest.mark.slow, pytest.mark.timeout(240)]
FRAMES_PER_DATAGRAM = 16
DATAGRAMS_PER_BURST = 64


def sync(client: MavClient, seq: int) -> None:
    """Wait until the vehicle has worked through everything queued before this PING."""
    for _ in range(20):
        client.send(mavlink.MAVLink_ping_message(0, seq, 0, 0))
        try:
            client.wait("PING", lambda m: m.seq == seq and m.target_system == 245, timeout=0.5)
            return
        except TimeoutError:
            continue  # a truncated fuzz frame swallowed our ping: send another
    raise AssertionError("vehicle stopped answering")


def fuzz(h: Harness, total: int, seed: int = 1) -> int:
    sysids = list(range(1, len(h.clients) + 1))
    gen = frames(seed, sysids)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sent = 0
    burst = 0
    try:
        while sent < total:
            for c in h.clients:
                for _ in range(DATAGRAMS_PER_BURST // len(h.clients)):
                    chunk = list(itertools.islice(gen, FRAMES_PER_DATAGRAM))
                    sock.sendto(b"".join(chunk), c.peer)
                    sent += len(chunk)
            burst += 1
            for c in h.clients:
                sync(c, burst)
            h.step(10_000)
            for c in h.clients:
                c.drain()
    finally:
        sock.close()
    return sent


def test_that_100k_mutated_frames_leave_every_vehicle_flying(make_sim) -> None:
    h = make_sim(4)
    sent = fuzz(h, 100_000)
    counters = h.ctl.call("state")["counters"]
    assert sent >= 100_000
    assert counters["rx_datagrams"] >= sent // FRAMES_PER_DATAGRAM  # nothing lost in socket buffers
    print(f"fuzz: {sent} frames, counters {counters}")
    assert counters.get("handler_errors", 0) == 0 and counters.get("rx_parse_errors", 0) == 0
    assert counters["rx_bad_crc"] > 10_000 and counters["rx_mavlink1"] > 0
    assert counters["invalid_setpoint"] > 0 and counters["wrong_target"] > 0
    for i in range(4):
        airborne_offboard(h, i)
    for _ in range(30):
        for i, c in enumerate(h.clients):
            c.setpoint(MASK_VEL_YAW, vel=(0.0, 1.0, 0.0), target=i + 1)
        h.step(100_000, [1, 2, 3, 4])
    for sysid, v in h.ctl.call("state")["vehicles"].items():
        assert v["mode"] == "OFFBOARD" and v["armed"], (sysid, v)
        assert v["ve"] == pytest.approx(1.0, abs=0.01) and abs(v["vn"]) < 0.01
