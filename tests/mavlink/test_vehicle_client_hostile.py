"""Hostile MAVLink at the companion's vehicle port: a corrupt link, a forger on another address, floods.

VehicleClient on a ``udpin`` port with a scripted UDP 'autopilot' (sysid 7) and a second socket
playing the attacker; time is an injected clock. Nothing sleeps: every wait is for a sync frame
that the vehicle sends after the hostile ones.
"""

from __future__ import annotations

import itertools
import random
import select
import socket
from collections.abc import Iterator

import pytest
from pymavlink.dialects.v20 import common as mavlink

from mass_fleet.mavlink.link import MAX_DATAGRAM_BYTES
from mass_fleet.mavlink.vehicle import VehicleClient
from helpers import free_udp_port
from sim_vehicles.fuzz import frames

SYSID = 7
PX4_OFFBOARD = 0x06060000
PX4_LOITER = 0x03040000


class Peer:
    """A UDP socket on 127.0.0.1 that writes to the client's port and reads what it sends back."""

    def __init__(self, client_port: int, sysid: int = SYSID) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.dest = ("127.0.0.1", client_port)
        self.codec = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=1)

    @property
    def address(self) -> tuple[str, int]:
        return self.sock.getsockname()  # type: ignore[no-any-return]

    def raw(self, data: bytes) -> None:
        self.sock.sendto(data, self.dest)

    def send(self, msg: mavlink.MAVLink_message) -> None:
        self.raw(msg.pack(self.codec))

    def heartbeat(self, custom_mode: int = PX4_LOITER) -> None:
        self.send(mavlink.MAVLink_heartbeat_message(2, 12, 29, custom_mode, 4, 3))

    def position(self, stamp_ms: int, north_m: float = 1.0) -> None:
        self.send(mavlink.MAVLink_local_position_ned_message(stamp_ms, north_m, 2.0, -3.0, 0.1, 0.2, 0.3))

    def pending(self) -> list[bytes]:
        """Datagrams already delivered to this socket (loopback delivers inside the sender's sendto)."""
        out = []
        while select.select([self.sock], [], [], 0)[0]:
            out.append(self.sock.recv(65535))
        return out

    def close(self) -> None:
        self.sock.close()


class FakeClock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


@pytest.fixture
def link() -> Iterator[tuple[VehicleClient, Peer, Peer, FakeClock]]:
    """A client, its vehicle and an attacker, each on its own 127.0.0.1 port."""
    clock = FakeClock()
    port = free_udp_port()
    client = VehicleClient(f"udpin://127.0.0.1:{port}", clock=clock)
    vehicle, attacker = Peer(port), Peer(port)
    yield client, vehicle, attacker, clock
    client.close()
    vehicle.close()
    attacker.close()


def poll_until(client: VehicleClient, cond, what: str) -> None:  # noqa: ANN001
    """Poll until cond(); what it waits for is already in the socket buffer or on its way (loopback)."""
    for _ in range(500):
        client.poll()
        if cond():
            return
        select.select([client.fileno()], [], [], 0.01)
    raise AssertionError(f"never: {what}")


def synced(client: VehicleClient, vehicle: Peer, stamp_ms: int) -> None:
    """The vehicle's position stamped ``stamp_ms`` has been handled: everything sent before it too."""
    vehicle.position(stamp_ms)
    poll_until(client, lambda: client.position is not None and client.position.time_boot_ms == stamp_ms,
               f"position {stamp_ms}")


def connect(client: VehicleClient, vehicle: Peer) -> None:
    vehicle.heartbeat()
    poll_until(client, lambda: client.connected, "connected")
    synced(client, vehicle, 1)


def test_that_frames_from_another_address_are_dropped_unparsed_even_when_they_forge_the_vehicle(link) -> None:  # noqa: ANN001
    # given a client connected to its vehicle, which an attacker wrote to before the vehicle did
    client, vehicle, attacker, clock = link
    attacker.raw(b"hello?")
    poll_until(client, lambda: client.counters["rx_garbage"] == 1, "the attacker's first datagram")
    connect(client, vehicle)
    assert client.peer == vehicle.address
    attacker.pending()
    # when the attacker sends garbage, a bad-CRC frame, the vehicle's own sysid in another mode and at
    # another position, CRC-valid fuzz frames forging the vehicle's sysid, and an oversized datagram
    forged = mavlink.MAVLink_local_position_ned_message(2, 99.0, 99.0, -99.0, 0, 0, 0).pack(attacker.codec)
    hostile = [b"\x00garbage\xff" * 4, forged[:-1] + bytes([forged[-1] ^ 0xFF]), forged,
               mavlink.MAVLink_heartbeat_message(2, 12, 29, PX4_LOITER, 4, 3).pack(attacker.codec),
               *itertools.islice(frames(3, [SYSID]), 2000)]
    for start in range(0, len(hostile), 100):  # in bursts a socket buffer holds
        for data in hostile[start:start + 100]:
            attacker.raw(data)
        synced(client, vehicle, 2 + start)
    attacker.raw(bytes(MAX_DATAGRAM_BYTES + 1))
    synced(client, vehicle, 5000)
    # then each is counted and dropped, the vehicle's data stands and the link stays up
    assert client.counters["rx_foreign_address"] == len(hostile)
    assert client.counters["rx_oversized"] == 1
    assert client.counters["rx_garbage"] == 1 and client.counters["rx_foreign_sysid"] == 0  # none was parsed
    assert client.position.north_m == 1.0 and client.connected
    # and from the vehicle's sysid lock on, we write to the vehicle only, never to the attacker
    clock.t += 1.0
    client.send_setpoint((1.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    client.poll()  # due: our 1 Hz companion HEARTBEAT
    to_vehicle = vehicle.pending()
    assert len(to_vehicle) >= 2
    assert attacker.pending() == []


def test_that_a_lost_vehicle_may_come_back_from_a_new_address(link) -> None:  # noqa: ANN001
    # given a connected vehicle that then falls silent for longer than the heartbeat timeout
    client, vehicle, _attacker, clock = link
    connect(client, vehicle)
    clock.t += 3.5
    client.poll()
    assert client.lost
    # when it restarts on a new port and sends its HEARTBEAT from there
    restarted = Peer(vehicle.dest[1])
    try:
        restarted.heartbeat()
        poll_until(client, lambda: client.connected, "reconnected")
        # then that address is the vehicle's from now on, and the old one is a stranger
        assert client.peer == restarted.address
        vehicle.position(50, north_m=7.0)
        synced(client, restarted, 3)
        assert client.counters["rx_foreign_address"] == 1 and client.position.north_m == 1.0
    finally:
        restarted.close()


def test_that_a_corrupt_link_from_the_vehicle_itself_is_counted_and_dropped(link) -> None:  # noqa: ANN001
    # given a connected vehicle
    client, vehicle, _attacker, _clock = link
    connect(client, vehicle)
    rng = random.Random(11)
    fuzz = frames(5, [SYSID])  # bit flips, truncations, garbage, wrong lengths, MAVLink 1, foreign sysids
    sent = 0
    # when 10 000 hostile frames arrive from the vehicle's own address, 1-16 per datagram, in bursts
    burst = 0
    while sent < 10_000:
        for _ in range(50):
            chunk = list(itertools.islice(fuzz, rng.randint(1, 16)))
            vehicle.raw(b"".join(chunk))
            sent += len(chunk)
        burst += 1
        synced(client, vehicle, 10 + burst)
    # and an oversized datagram, and a CRC-valid position with a NaN from the vehicle's sysid
    vehicle.raw(bytes(60_000))
    vehicle.send(mavlink.MAVLink_local_position_ned_message(999, float("nan"), 0.0, 0.0, 0.0, 0.0, 0.0))
    synced(client, vehicle, 1000)
    # then nothing raised, each kind was counted, and the vehicle's last good position stands
    assert sent >= 10_000
    c = client.counters
    assert c["rx_garbage"] > 100 and c["rx_foreign_sysid"] > 100 and c["rx_other_component"] == 0
    assert c["rx_oversized"] == 1 and c["rx_non_finite"] == 1
    assert client.connected and client.position.time_boot_ms == 1000 and client.position.north_m == 1.0


def test_that_telemetry_queued_while_the_caller_was_busy_is_discarded_unread(link) -> None:  # noqa: ANN001
    # given a vehicle that sent heartbeats and positions while nobody read the socket
    client, vehicle, _attacker, _clock = link
    for k in range(50):
        vehicle.heartbeat()
        vehicle.position(k)
    # when the queue is discarded, then fresh telemetry arrives
    dropped = client.discard_queued()
    connect(client, vehicle)
    # then none of the stale datagrams was parsed, and the link came up on the fresh ones
    assert dropped == 100 and client.counters["rx_discarded"] == 100
    assert client.counters["rx_messages"] == 2 and client.position.time_boot_ms == 1


def test_that_a_udpout_link_drops_datagrams_from_others_too() -> None:
    # given a vehicle bound on a port and a client sending to it (udpout), connected by its HEARTBEAT
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    client = VehicleClient(f"udpout://127.0.0.1:{sock.getsockname()[1]}", clock=FakeClock())
    attacker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        client.poll()  # our companion HEARTBEAT tells the vehicle where we are
        assert select.select([sock], [], [], 2.0)[0]
        _, ours = sock.recvfrom(65535)
        codec = mavlink.MAVLink(None, srcSystem=SYSID, srcComponent=1)
        sock.sendto(mavlink.MAVLink_heartbeat_message(2, 12, 29, PX4_OFFBOARD, 4, 3).pack(codec), ours)
        poll_until(client, lambda: client.connected, "connected")
        # when another socket sends a position forged with the vehicle's sysid, then the vehicle its own
        attacker.sendto(mavlink.MAVLink_local_position_ned_message(1, 99.0, 0, 0, 0, 0, 0).pack(codec), ours)
        sock.sendto(mavlink.MAVLink_local_position_ned_message(2, 1.0, 0, 0, 0, 0, 0).pack(codec), ours)
        poll_until(client, lambda: client.position is not None, "position")
        # then only the vehicle's was taken
        assert client.position.north_m == 1.0 and client.counters["rx_foreign_address"] == 1
    finally:
        client.close()
        sock.close()
        attacker.close()
