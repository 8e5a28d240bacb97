"""VehicleLink on its own over 127.0.0.1: decoded datagrams out, the peer lock, sends to the peer only.

The vehicle and a stranger are plain UDP sockets; nothing sleeps (loopback delivers inside sendto).
"""

from __future__ import annotations

import select
import socket
from collections import Counter
from collections.abc import Iterator
from typing import Any

import pytest
from pymavlink.dialects.v20 import common as mavlink

from mass_fleet.mavlink import messages
from mass_fleet.mavlink.fastpath import PositionFrame
from mass_fleet.mavlink.link import VehicleLink
from mass_fleet.mavlink.urls import parse_vehicle_url
from helpers import free_udp_port


class Owner:
    """What a link's owner is told: message batches, fast-path positions, the death."""

    def __init__(self) -> None:
        self.batches: list[list[Any]] = []
        self.positions: list[PositionFrame] = []
        self.dead: list[str] = []

    def messages(self, msgs: list[Any]) -> int:
        self.batches.append(msgs)
        return len(msgs)

    def position(self, frame: PositionFrame) -> int:
        self.positions.append(frame)
        return 1


def udp_socket() -> socket.socket:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    return sock


def pending(sock: socket.socket) -> list[bytes]:
    out = []
    while select.select([sock], [], [], 0)[0]:
        out.append(sock.recv(65535))
    return out


@pytest.fixture
def rig() -> Iterator[tuple[VehicleLink, Owner, socket.socket, socket.socket]]:
    port = free_udp_port()
    owner = Owner()
    link = VehicleLink(parse_vehicle_url(f"udpin://127.0.0.1:{port}"), source_system=1, source_component=191,
                       counters=Counter(), on_messages=owner.messages, on_dead=owner.dead.append)
    vehicle, stranger = udp_socket(), udp_socket()
    vehicle.connect(("127.0.0.1", port))
    stranger.connect(("127.0.0.1", port))
    yield link, owner, vehicle, stranger
    link.close()
    vehicle.close()
    stranger.close()


CODEC = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
HEARTBEAT = mavlink.MAVLink_heartbeat_message(2, 12, 29, 0, 4, 3).pack(CODEC)
POSITION = mavlink.MAVLink_local_position_ned_message(1000, 1.0, 2.0, -3.0, 0.0, 0.0, 0.0).pack(CODEC)


def test_that_a_locked_link_hears_its_peer_only_until_it_is_released(rig) -> None:  # noqa: ANN001
    link, owner, vehicle, stranger = rig
    # given a link that took the vehicle's HEARTBEAT and locked onto its address
    vehicle.send(HEARTBEAT)
    assert link.receive() == 1 and owner.batches[0][0].get_type() == "HEARTBEAT"
    link.lock_peer()
    assert link.peer == vehicle.getsockname()
    # when a stranger and then the vehicle send a position, and the link sends a message
    stranger.send(POSITION)
    vehicle.send(POSITION)
    assert link.receive() == 1
    link.send(messages.companion_heartbeat())
    # then the stranger's was dropped unparsed, and only the vehicle hears from us
    assert link.counters["rx_foreign_address"] == 1 and len(owner.batches) == 2
    assert len(pending(vehicle)) == 1 and pending(stranger) == []
    # and once released (the vehicle lost), the stranger is heard, and may be locked onto
    link.release_peer()
    stranger.send(HEARTBEAT)
    assert link.receive() == 1
    link.lock_peer()
    assert link.peer == stranger.getsockname()


def test_that_the_fast_path_takes_a_lone_position_and_leaves_the_rest_to_pymavlink(rig) -> None:  # noqa: ANN001
    link, owner, vehicle, _stranger = rig
    # given a link with the fast path on
    link.on_position = owner.position
    # when a lone position, a position with a HEARTBEAT in one datagram, and garbage arrive
    vehicle.send(POSITION)
    vehicle.send(POSITION + HEARTBEAT)
    vehicle.send(b"\xfd\x09garbage")
    assert link.receive() == 3
    # then the first went the fast way, the pair through pymavlink, and the garbage was counted
    assert [(p.time_boot_ms, p.x) for p in owner.positions] == [(1000, 1.0)]
    assert [[m.get_type() for m in batch] for batch in owner.batches] == [["LOCAL_POSITION_NED", "HEARTBEAT"]]
    assert link.counters["rx_garbage"] == 1 and owner.dead == []


def test_that_setpoints_go_out_the_struct_way_as_pymavlink_would_send_them(rig) -> None:  # noqa: ANN001
    link, _owner, vehicle, _stranger = rig
    # given a link that heard its vehicle, and a codec that numbers frames as the link's does
    vehicle.send(HEARTBEAT)
    link.receive()
    codec = mavlink.MAVLink(None, srcSystem=1, srcComponent=191)
    specs = [messages.velocity_accel_setpoint(2, (1.0, -0.5, 0.0), (0.2, 0.0, 0.0), None, 1000),
             messages.companion_heartbeat(),
             messages.trajectory_setpoint(2, (3.0, 4.0, -5.0), (1.0, 0.0, 0.0), (0.0, 0.1, 0.0), None, 1020)]
    # when it sends a setpoint, a heartbeat (pymavlink's path) and another setpoint
    for spec in specs:
        link.send(spec)
    # then the vehicle gets the bytes pymavlink would have sent, numbered one after the other
    expected = []
    for spec in specs:
        expected.append(bytes(messages.to_message(spec).pack(codec)))
        codec.seq += 1
    assert pending(vehicle) == expected
    assert link.counters["tx_messages"] == 3
